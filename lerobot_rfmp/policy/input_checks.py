"""The checks of what enters and leaves an RFMP policy: observations, base samples, left-overs and training
windows (each a ValueError naming the input and what is wrong), and every returned chunk."""

from collections.abc import Callable

import numpy as np
import torch
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor

from lerobot_rfmp.geometry.action_space import ActionSpace
from lerobot_rfmp.policy.compiled_sampler import manifold_error, rows_up_to_last_nonzero, runs_compiled


class InputChecks:
    """The policy's checks, on its config, action space and device.

    Args:
        config: The policy's `RFMPConfig` (features, horizon, manifold tolerance).
        action_space: Its `ActionSpace` (point checks and quaternion factors).
        observation_keys: The features of an observation the policy takes (`RFMPModel.observation_keys`: the
            cameras, then `observation.state` where the policy observes it).
        device: Gives the device the policy's tensors are on (it moves with the policy).
    """

    def __init__(
        self, config, action_space: ActionSpace, observation_keys: list[str], device: Callable[[], torch.device]
    ):
        self.config = config
        self.action_space = action_space
        self.observation_keys = observation_keys
        self.uses_state = OBS_STATE in observation_keys
        self.device = device

    def observation(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """The observation's features as the model takes them (`model_input`), checked.

        Raises:
            ValueError: A feature is missing, the state is not (B, state_dim) on the manifold, or an image is not
                (B, 3, H, W) of the config's shape and finite.
        """
        self.present(batch, self.observation_keys, "observation")
        batch = {key: self.model_input(key, batch[key]) for key in self.observation_keys}
        if self.uses_state:
            state = batch[OBS_STATE]
            expected = self.config.robot_state_feature.shape[0]
            if state.ndim != 2 or state.shape[-1] != expected:
                raise ValueError(f"'{OBS_STATE}' must have shape (batch, {expected}). Got {tuple(state.shape)}.")
            self.on_manifold(OBS_STATE, state)
        for key in self.config.image_features:
            self.image(key, batch[key], leading_dims=1)
        return batch

    def batch_size(self, batch: dict[str, Tensor]) -> int:
        """The observation's batch size (its first feature's, as `model_input` batches it)."""
        self.present(batch, self.observation_keys, "observation")
        return self.model_input(self.observation_keys[0], batch[self.observation_keys[0]]).shape[0]

    def training_batch(self, batch: dict[str, Tensor]) -> None:
        """A batch of training windows must hold the observations and actions, the actions and states on the
        manifold without sign flips of their quaternions (`hemisphere_continuity`), and images (B, T, 3, H, W) of
        the config's shape, finite; raises ValueError otherwise."""
        self.present(batch, (*self.observation_keys, ACTION), "batch")
        for key in (ACTION, *([OBS_STATE] if self.uses_state else [])):
            self.on_manifold(key, batch[key])
        self.hemisphere_continuity(batch)
        for key in self.config.image_features:
            self.image(key, batch[key], leading_dims=2)

    def chunk(self, chunk: Tensor) -> Tensor:
        """The chunk the policy returns, after checking that it is finite and on the manifold (once per chunk)."""
        reason = self._off_manifold(chunk)
        if reason is not None:
            raise RuntimeError(
                f"The action chunk the policy computed is not on its manifold '{self.config.manifold}': {reason}. "
                "Its inputs were checked, so the likely cause is the policy itself: weights or normalization "
                "statistics with NaN or infinite values (a diverged training, or a dataset with non-finite frames), "
                "or a `noise` base sample far off the base distribution."
            )
        return chunk

    def left_over(self, left_over: Tensor | None, batch_size: int, delay: int) -> Tensor | None:
        """The left-over chunk on the policy's device, without LeRobot's zero padding and cut to the horizon. A
        delay past the left-over's end pins only the rows it has.

        Args:
            left_over: `predict_action_chunk`'s `prev_chunk_left_over`, (L, D) or (B, L, D); None: none.
            batch_size: The observation's batch size.
            delay: `predict_action_chunk`'s `inference_delay`.

        Returns:
            The left-over (B, L, D), or None.

        Raises:
            ValueError: A delay that is not an integer from 0 to the horizon, a left-over of another shape, or rows
                off the manifold.
        """
        horizon, action_dim = self.config.horizon, self.action_space.dim
        if isinstance(delay, bool) or not isinstance(delay, int | np.integer) or not 0 <= delay <= horizon:
            raise ValueError(
                f"`inference_delay` must be an integer from 0 to the chunk's horizon {horizon}: the chunk holds "
                f"{horizon} actions. Got {delay!r}."
            )
        if left_over is None:  # nothing to continue: the first chunk, or the queue ran empty
            return None
        left_over = _float32_on(torch.as_tensor(left_over), self.device())
        if left_over.ndim == 2:
            left_over = left_over.unsqueeze(0).expand(batch_size, -1, -1)
        if left_over.ndim != 3 or left_over.shape[0] != batch_size or left_over.shape[-1] != action_dim:
            raise ValueError(
                f"`prev_chunk_left_over` must have shape (steps, {action_dim}) or ({batch_size}, steps, "
                f"{action_dim}). Got {tuple(left_over.shape)}."
            )
        left_over = left_over[:, : min(self._rows_up_to_last_nonzero(left_over), horizon)]
        self.on_manifold("prev_chunk_left_over", left_over)
        return left_over

    def _rows_up_to_last_nonzero(self, left_over: Tensor) -> int:
        if self._compiled(left_over):
            return rows_up_to_last_nonzero(left_over)
        real = (left_over != 0).any(dim=-1).any(dim=0).nonzero()
        return int(real[-1]) + 1 if len(real) else 0

    def model_input(self, key: str, value) -> Tensor:
        """An observation as a float32 tensor on the policy's device with a batch dimension: NumPy arrays, other
        real dtypes and a single unbatched frame (as LeRobot's preprocessor would batch it) are accepted.

        Raises:
            TypeError: `value` is neither a tensor nor a NumPy array.
            ValueError: It holds complex or boolean values, or an empty batch.
        """
        if not isinstance(value, Tensor | np.ndarray):
            raise TypeError(f"'{key}' must be a torch tensor or a NumPy array. Got {type(value).__name__}.")
        value = torch.as_tensor(value)
        if value.is_complex() or value.dtype == torch.bool:
            raise ValueError(f"'{key}' must hold real numbers. Got dtype {value.dtype}.")
        frame_dims = 1 if key == OBS_STATE else 3
        if value.ndim == frame_dims:
            value = value.unsqueeze(0)
        if value.ndim > 0 and value.shape[0] == 0:
            raise ValueError(f"'{key}' holds an empty batch: pass at least one observation.")
        return _float32_on(value, self.device())

    def noise(self, noise, batch_size: int) -> None:
        """A given base sample must be a tensor (B, action_dim) on the manifold, finite."""
        shape = (batch_size, self.action_space.dim)
        if not isinstance(noise, Tensor) or tuple(noise.shape) != shape:
            got = tuple(noise.shape) if isinstance(noise, Tensor) else type(noise).__name__
            raise ValueError(f"`noise` must be a tensor of shape {shape}, a base sample per batch row. Got {got}.")
        self.on_manifold("noise", noise)

    @staticmethod
    def present(batch: dict[str, Tensor], keys, what: str) -> None:
        """Raise ValueError naming `what` (e.g. "observation") unless `batch` holds every one of `keys`."""
        for key in keys:
            if key not in batch:
                raise ValueError(f"The {what} has no '{key}' feature, which RFMP needs. Got keys {sorted(batch)}.")

    def image(self, key: str, value: Tensor, leading_dims: int) -> None:
        """Raise ValueError unless the camera `key`'s images are finite and (*leading, 3, H, W) of the config's
        shape, with `leading_dims` leading dimensions (1: a batch, 2: a batch of windows)."""
        expected = tuple(self.config.image_features[key].shape)
        if value.ndim != leading_dims + 3 or tuple(value.shape[-3:]) != expected:
            dims = "(batch, " + ("time, " if leading_dims == 2 else "") + ", ".join(map(str, expected)) + ")"
            raise ValueError(f"'{key}' must have shape {dims}. Got {tuple(value.shape)}.")
        if not torch.isfinite(value).all():
            raise ValueError(f"'{key}' contains NaN or infinite values.")

    def on_manifold(self, key: str, value: Tensor) -> None:
        """Raise ValueError naming `key` unless `value` (..., D) is finite and on the manifold to `manifold_atol`."""
        reason = self._off_manifold(value)
        if reason is not None:
            raise ValueError(f"'{key}' is not on the manifold '{self.config.manifold}': {reason}.")

    def _off_manifold(self, value: Tensor) -> str | None:
        """What is wrong with points (..., D): None where they are finite and on the manifold to `manifold_atol`.
        With the compiled sampler one compiled function tells points that pass; the tensor check tells the rest."""
        atol = self.config.manifold_atol
        if self._compiled(value) and manifold_error(value, self.action_space.chunk_geometry) <= atol:
            return None
        return self.action_space.check_point(value, atol)[1]

    def _compiled(self, value: Tensor) -> bool:
        return self.config.compiled_sampler and runs_compiled(value)

    def hemisphere_continuity(self, batch: dict[str, Tensor]) -> None:
        """Refuse training windows whose unit quaternions change sign from one frame to the next.

        The action window holds consecutive frames; the state window is checked where its frames are consecutive
        too (`observation_stride` 1: farther apart, a large rotation may give a negative dot product).
        """
        action_space = self.action_space
        if not action_space.quaternion_slices:
            return
        keys = [ACTION] + ([OBS_STATE] if self.uses_state and self.config.observation_stride == 1 else [])
        for key in keys:
            flips = action_space.hemisphere_flips(batch[key], batch[f"{key}_is_pad"])
            if flips.any():
                row = int(flips.nonzero()[0, 0])
                episodes = batch.get("episode_index")
                where = f"episode {int(episodes.flatten()[row])}" if episodes is not None else f"batch row {row}"
                raise ValueError(
                    f"The unit quaternions of '{key}' change sign between consecutive frames in {where} (dot product "
                    "< 0): q and -q are the same orientation, but the flow would learn a half turn of S^3 there. "
                    "Choose each quaternion's hemisphere continuously in the data: negate q_k where its dot product "
                    "with q_{k-1} is negative (`lerobot_rfmp.geometry.quaternions.continuous_hemisphere`)."
                )


def _float32_on(value: Tensor, device: torch.device) -> Tensor:
    """`value` as float32 on `device`; itself where it is already (a call of `to` costs microseconds even then)."""
    if value.dtype == torch.float32 and value.device == device:
        return value
    return value.to(device=device, dtype=torch.float32)
