"""Riemannian Flow Matching Policy (Braun, Jaquier, Rozo, Asfour: IROS 2024).

The policy class is LeRobot's adapter (action queue, EMA, loading and training hooks) over its components: `RFMPModel`
owns the loss and the sampling, `observation_history.ObservationHistory` the kept observations and the context draw,
`chunk_continuation.ChunkContinuation` the continuation of each chunk and real-time chunking,
`episode_base_sample.EpisodeBaseSample` each chunk's base sample, `input_checks.InputChecks` what enters and leaves,
and `config_changes.ConfigChangeCheck` the config's settings against those the policy was built with.
"""

import contextvars
import copy
from collections import deque
from contextlib import nullcontext
from pathlib import Path

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from lerobot_rfmp.geometry.action_space import ActionSpace
from lerobot_rfmp.geometry.manifolds import factor_codes
from lerobot_rfmp.geometry.ode_solvers import solve_flow
from lerobot_rfmp.policy.checkpoint_checks import (
    MANIFOLD_BUFFER,
    check_features_as_trained,
    check_processor_statistics,
    checked_weights,
    read_config,
    require_rfmp_config,
)
from lerobot_rfmp.policy.chunk_continuation import ChunkContinuation
from lerobot_rfmp.policy.compiled_sampler import (
    base_points_compiled,
    compiled_solve_applies,
    runs_compiled,
    solve_compiled,
    warm_up_compiled_sampler,
)
from lerobot_rfmp.policy.config_changes import ConfigChangeCheck
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.episode_base_sample import EpisodeBaseSample
from lerobot_rfmp.policy.flow_matching import flow_matching_loss
from lerobot_rfmp.policy.in_memory_windows import FRAME_INDEX, load_in_memory_windows
from lerobot_rfmp.policy.input_checks import InputChecks
from lerobot_rfmp.policy.observation_history import ObservationHistory
from lerobot_rfmp.policy.processor_rfmp import (
    check_dataset_statistics,
)
from lerobot_rfmp.policy.training_samples import build_training_samples
from lerobot_rfmp.policy.validation import config_errors_logged, lerobot_cli_integer
from lerobot_rfmp.policy.vector_field import MLPVectorField
from lerobot_rfmp.policy.vision import ImageEncoder, encoder_autocast_dtype, warn_of_emulated_bfloat16

# Added to the training generator's seed per process rank (the 64-bit golden ratio): two processes (up to 1024 ranks
# apart) would share a seed only at updates more than 10^15 apart, so none draws what another one draws.
_RANK_SEED_STRIDE = 0x9E3779B97F4A7C15
# The batch key of LeRobot's frame index (`index`, consecutive within an episode, which LeRobot's processors pass
# through, `in_memory_windows.FRAME_INDEX`): where `predict_action_chunk`'s batch holds it, it numbers the
# observation's control step (`lerobot-rfmp-policy-server` sets it to the step LeRobot's async robot client stamps
# the observation with, `ObservationHistory.chunk_frame`); a training batch of single frames is windowed by it.
# True while `RFMPPolicy.from_pretrained` builds a policy: its weights then come from the checkpoint, so the
# training-time `pretrained_backbone_weights` file is not read (it need not exist where the checkpoint is loaded).
_LOADING_CHECKPOINT = contextvars.ContextVar("rfmp_loading_checkpoint", default=False)
# LeRobot's training commands: `check_before_training` reads their `--steps` (a TrainPipelineConfig field).
_TRAINING_PROGRAMS = ("lerobot-train", "lerobot_train")


class RFMPPolicy(PreTrainedPolicy):
    """RFMP: receding-horizon action chunks sampled by integrating a flow-matching vector field on a manifold."""

    config_class = RFMPConfig
    name = "rfmp"

    def __init__(
        self,
        config: RFMPConfig,
        dataset_stats: dict[str, dict[str, Tensor]] | None = None,
        dataset_meta=None,
        **kwargs,
    ):
        """
        Args:
            config: Policy configuration class instance.
            dataset_stats: The dataset's normalization statistics (LeRobot's factory passes them), checked to be
                finite for the config's features; the processors normalize with them.
            dataset_meta: The dataset's metadata (LeRobot's `make_policy` passes it): the manifold comes from its
                declaration where the config has none, and must agree with it otherwise
                (`RFMPConfig.resolve_manifold`).
            **kwargs: Further factory arguments, unused.
        """
        require_rfmp_config(config)
        config.resolve_manifold(dataset_meta)
        config.resolve_training_recipe()
        super().__init__(config)
        config.validate_features()
        if dataset_stats is not None:
            check_dataset_statistics(config, dataset_stats)
        self.config = config
        # Training windows gathered from the dataset in memory, where the loader delivers single frames.
        self.in_memory_windows = (
            load_in_memory_windows(config, dataset_meta, dataset_stats)
            if config.gathers_windows_in_memory and hasattr(dataset_meta, "root")
            else None
        )
        self.model = RFMPModel(config)
        # The averaged weights are saved with the checkpoint and used for every prediction.
        self.ema_model = copy.deepcopy(self.model).requires_grad_(False)
        self.ema_model.config = config  # one config, so that changes of the sampling settings reach the sampler
        self.config_changes = ConfigChangeCheck(config)
        self.register_buffer(MANIFOLD_BUFFER, factor_codes(config.manifold, self.model.action_dim))
        self.register_buffer("ema_updates", torch.zeros((), dtype=torch.long))
        # Training draws come from a generator seeded by (training_seed, update count, process rank), not from the
        # global RNG: a resumed run then draws exactly what the uninterrupted one would have (`_training_generator`).
        self.register_buffer("training_seed", torch.randint(0, 2**62, (), dtype=torch.long))
        self.checks = InputChecks(
            config, self.model.action_space, self.model.observation_keys, lambda: self.ema_updates.device
        )
        self.history = ObservationHistory(config)
        # The chunk geometry: the same maps as the geoopt manifold, in fewer tensor operations.
        self.continuation = ChunkContinuation(self.model.action_space.chunk_geometry, config, self.checks.chunk)
        self.base_sample = EpisodeBaseSample(config, self.ema_model.sample_base, self.checks.noise)
        if config.compiled_sampler:
            warm_up_compiled_sampler()  # at load time, not at the first chunk of a real-time loop
        self.reset()

    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path: str | Path, *, config: RFMPConfig | None = None, strict: bool = True, **kwargs
    ) -> "RFMPPolicy":
        """LeRobot's loading, with every weight from the checkpoint (see `_LOADING_CHECKPOINT`), checked.

        Args:
            pretrained_name_or_path: A checkpoint directory (`pretrained_model`) or a Hub repository id.
            config: The config to build the policy with (as `lerobot-eval` makes it from an environment); None: the
                checkpoint's `config.json`.
            strict: Refuse a weights file that misses tensors or has others (never random weights); False accepts
                them, as LeRobot's loading does by default.
            **kwargs: LeRobot's further loading arguments (`map_location`, Hub options, config overrides).

        Returns:
            The policy with the checkpoint's weights, in eval mode.

        Raises:
            ValueError: Naming the file, for a `config.json` that does not parse, features that differ from those
                the checkpoint was trained with, a weights file that does not read, misses tensors or has others
                (strict), tensors of other shapes or with NaN or infinite values, weights trained on another
                manifold than the config's, and normalization statistics of the processors that are not finite or
                do not fit the features (`_load_as_safetensor`).
        """
        directory = Path(pretrained_name_or_path)
        if directory.is_dir():
            if config is None:
                config = read_config(directory, **kwargs)
            check_features_as_trained(config, directory)
        token = _LOADING_CHECKPOINT.set(True)
        try:
            return super().from_pretrained(pretrained_name_or_path, config=config, strict=strict, **kwargs)
        finally:
            _LOADING_CHECKPOINT.reset(token)

    @classmethod
    def _load_as_safetensor(cls, model: "RFMPPolicy", model_file: str, map_location: str, strict: bool):
        """Load the weights of `model_file` into `model` after the checks of `from_pretrained`
        (`checkpoint_checks.checked_weights`); LeRobot moves the policy to its device afterwards."""
        tensors = checked_weights(model_file, model.state_dict(), model.config, model.model.action_dim, strict)
        model.load_state_dict(tensors, strict=False)
        check_processor_statistics(model.config, Path(model_file).parent)
        return model

    def get_optim_params(self) -> dict:
        # LeRobot calls this once per training run (fresh or resumed), before the first update, and nowhere else.
        self.check_before_training()
        return self.model.parameters()

    def check_before_training(self) -> None:
        """Fail now, not after training: `lerobot-train --steps` must be at least 1 (LeRobot would end at once and
        write nothing), and a run that ends in a push needs a well-formed `repo_id` and a Hub token."""
        from lerobot_rfmp.hub.checks import check_push_settings  # the Hub code only when training

        steps = lerobot_cli_integer(_TRAINING_PROGRAMS, "steps")
        if steps is not None and steps < 1:
            raise ValueError(
                f"lerobot-train's `--steps` is {steps}: the RFMP policy would not be trained at all (LeRobot ends "
                "the run before the first update and saves no checkpoint). Pass --steps=N with N >= 1."
            )
        check_push_settings(self.config)

    def reset(self):
        """Clear the observation history, the action queue, the continuation and the episode's base sample (call at
        the start of every episode)."""
        with config_errors_logged("RFMPConfig"):
            self.config.check_n_action_steps()
        self.history.reset()
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        # What has been sent and is still planned, which each new chunk continues.
        self.continuation.reset()
        self.base_sample.reset()

    def supports_rtc(self) -> bool:
        """RFMP continues a left-over chunk on its manifold (`predict_action_chunk`): LeRobot's real-time chunking
        engine (`lerobot-rollout --inference.type=rtc`) may drive it."""
        return True

    @torch.no_grad()
    def update(self):
        """Move the EMA weights towards the trained ones; LeRobot calls this after every optimizer step."""
        n = self.ema_updates.item()
        decay = min(self.config.ema_decay, (1 + n) / (10 + n))
        for ema, trained in zip(self.ema_model.parameters(), self.model.parameters(), strict=True):
            ema.lerp_(trained, 1 - decay)
        self.ema_updates += 1

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Flow-matching loss on a training batch.

        Args:
            batch: The preprocessed training windows, {
                "observation.state": (B, context_window + references_per_sample, state_dim),
                "observation.state_is_pad": (B, context_window + references_per_sample),
                "action": (B, references_per_sample + horizon - 1, action_dim),
                "action_is_pad": (B, references_per_sample + horizon - 1),
                "observation.image": (B, context_window + references_per_sample, 3, H, W), if the policy sees
                images,
            } or a batch of single frames with their `index` (B,), whose windows come from `in_memory_windows`.

        Returns:
            The loss and {"flow_matching_loss": its value}, as LeRobot's training loop logs it.

        Raises:
            ValueError: A feature is missing, or the actions or states are off the manifold, or images are not of
                the config's shape (`InputChecks.training_batch`).
        """
        if f"{ACTION}_is_pad" not in batch:
            batch = self._gather_windows(batch)
        self.checks.training_batch(batch)
        loss = self.model.compute_loss(batch, generator=self._training_generator(batch[ACTION].device))
        return loss, {"flow_matching_loss": loss.item()}

    def _gather_windows(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """The batch with the windows of its frames from the dataset held in memory in place of the frames."""
        if self.in_memory_windows is None:
            raise ValueError(
                f"The training batch holds single frames (no '{ACTION}_is_pad'), but this policy holds no dataset in "
                "memory to gather their windows from: it gathers them only when built with a local dataset's "
                "metadata and `in_memory_windows` on (`lerobot-train` on a state dataset). Load the batch with the "
                "config's `observation_window` and `action_window` as LeRobot's delta indices instead."
            )
        self.checks.present(batch, (FRAME_INDEX,), "batch")
        index = torch.as_tensor(batch[FRAME_INDEX])
        self.in_memory_windows.check_frames(index, batch)
        return {**batch, **self.in_memory_windows.windows(index)}

    def _training_generator(self, device: torch.device) -> torch.Generator:
        """The generator of this update's draws, seeded by (training_seed, update count, process rank).

        Under data parallelism (`accelerate launch`) every process holds the same `training_seed` and update count
        (DDP copies rank 0's buffers), so the rank tells the processes' draws apart; a single process is rank 0.
        """
        distributed = torch.distributed.is_available() and torch.distributed.is_initialized()
        rank = torch.distributed.get_rank() if distributed else 0
        seed = self.training_seed.item() + 1_000_003 * self.ema_updates.item() + _RANK_SEED_STRIDE * rank
        return torch.Generator(device=device).manual_seed(seed % 2**63)

    @torch.no_grad()
    def predict_action_chunk(
        self,
        batch: dict[str, Tensor],
        noise: Tensor | None = None,
        inference_delay: int = 0,
        prev_chunk_left_over: Tensor | None = None,
    ) -> Tensor:
        """An action chunk for the latest observation, given the kept history, that continues
        `prev_chunk_left_over` (real-time chunking, as LeRobot's RTC engine calls it).

        Args:
            batch: The preprocessed observation, as in `select_action`. It may hold the observation's control step as
                `"index"` (`FRAME_INDEX`, one integer for every row): the kept observations are then numbered by it,
                so that the context gap counts control steps however many of them pass between calls (LeRobot's
                async policy server calls once per received chunk request).
            noise: A base sample (B, action_dim) on the manifold to start the flow from; None: drawn.
            inference_delay: The rows of this chunk that are executed before it arrives (LeRobot's engine drops
                them): rows 0 to `inference_delay` - 1 become the left-over's, the later ones move toward it by
                `continuation_schedule` (`chunk_continuation.ChunkContinuation`).
            prev_chunk_left_over: The previous chunk's actions not yet executed, in the policy's normalized action
                space, (steps, action_dim) or (B, steps, action_dim): row i is planned for the same control step as
                row i of the new chunk, whose row 0 is the observation's own step (LeRobot's contract, as its
                `RTCProcessor` reads it). Trailing all-zero rows are padding (LeRobot pads to the execution
                horizon) and rows past the horizon are not used. LeRobot 0.6.1's engine passes its left-over one
                step later: run it with `lerobot_rfmp.robots.rtc_left_over`, which aligns it.

        Returns:
            The chunk (B, horizon, action_dim), normalized.

        Raises:
            ValueError: For a bad observation, `noise`, delay or left-over, a control step that goes back, a batch
                size that changed without `reset()`, or a config changed in what the networks were built with.
        """
        left_over = self.checks.left_over(prev_chunk_left_over, self.checks.batch_size(batch), inference_delay)
        self._observe(batch, self.history.chunk_frame(batch, self.continuation.steps_since_last_chunk(left_over)))
        chunk = self._predict_from_history(noise)
        return self.continuation.continue_left_over(
            chunk, left_over, inference_delay, lambda: self._start_of_motion(batch)
        )

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """The next action; replans every `n_action_steps` calls.

        Args:
            batch: The preprocessed observation {"observation.state": (B, state_dim), and/or "observation.image":
                (B, 3, H, W)}, one frame per call, the same environments in every call until `reset()`. Each frame
                is encoded once and kept.
            noise: A base sample (B, action_dim) on the manifold to start the flow from, used where this call
                replans; None: drawn.

        Returns:
            The action (B, action_dim), normalized.

        Raises:
            ValueError: For a bad observation or `noise`, a batch size that changed without `reset()`, or
                `n_action_steps` changed within an episode.
        """
        self._observe(batch)
        if not self._action_queue:
            if self.config.n_action_steps != self._action_queue.maxlen:
                with config_errors_logged("RFMPConfig"):
                    self.config.check_n_action_steps()
                    raise ValueError(
                        f"`n_action_steps` changed from {self._action_queue.maxlen} to {self.config.n_action_steps} "
                        "within an episode: call reset() first, the action queue is made there."
                    )
            chunk = self.continuation.continue_queue(
                self._predict_from_history(noise), self.config.n_action_steps, lambda: self._start_of_motion(batch)
            )
            self._action_queue.extend(chunk[:, : self.config.n_action_steps].transpose(0, 1))
        action = self._action_queue.popleft()
        self.continuation.sent(action)
        return action

    def _start_of_motion(self, batch: dict[str, Tensor]) -> list[Tensor]:
        """What the first chunk of an episode continues: the observed state (B, D) with `start_from_state`, as the
        last executed action; nothing otherwise."""
        if not self.config.start_from_state:
            return []
        if OBS_STATE not in batch:
            raise ValueError(
                f"`start_from_state` continues the first chunk from '{OBS_STATE}', which the observation lacks (keys "
                f"{sorted(batch)}): give the policy the state (the LASA environment's --env.obs_type=pixels_agent_pos) "
                "or pass --policy.start_from_state=false."
            )
        return [self.checks.model_input(OBS_STATE, batch[OBS_STATE])]

    def _observe(self, batch: dict[str, Tensor], frame: int | None = None) -> None:
        """Check, encode and keep the observation as frame number `frame` (`ObservationHistory.keep`)."""
        observation = self.checks.observation(batch)
        self.history.check_batch_size(observation[self.model.observation_keys[0]].shape[0])
        self.history.keep(self.ema_model.encode_observations(observation), frame)

    def _predict_from_history(self, noise: Tensor | None) -> Tensor:
        self.config_changes.check()
        reference, context, gap = self.history.draw_context()
        noise = self.base_sample.for_chunk(noise, reference)
        # Under mixed precision only the image encoder runs in the lower precision, never the solve (the context
        # is entered only where autocast is on: entering it costs more than the check).
        device = reference.device.type
        without_autocast = torch.autocast(device, enabled=False) if torch.is_autocast_enabled(device) else nullcontext()
        with without_autocast:
            return self.ema_model.generate_actions(reference, context, gap, noise=noise)

    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None):
        """The Hub model card of this policy (`lerobot_rfmp.hub.model_card`); LeRobot's push calls it.

        Args:
            dataset_repo_id: The training dataset's repository id.
            model_type: LeRobot's policy type, unused (the card names RFMP).
            license: The card's licence identifier; None: "apache-2.0".
            tags: Extra tags.
            cfg: The run's `TrainPipelineConfig`, if known.
            dataset_meta: The training dataset's `LeRobotDatasetMetadata`, if known.
        """
        from lerobot_rfmp.hub.model_card import policy_model_card  # the Hub code only when pushing

        return policy_model_card(self, dataset_repo_id, license, tags, cfg=cfg, dataset_meta=dataset_meta)


class RFMPModel(nn.Module):
    """The vector field with the flow-matching loss and the ODE sampler."""

    def __init__(self, config: RFMPConfig):
        super().__init__()
        self.config = config
        self.action_dim = config.action_feature.shape[0]
        self.action_space = ActionSpace.from_config(config)  # the states live on the same manifold
        # A frame's features: the image features of each camera, then the state when it is used.
        self.uses_state = config.robot_state_feature is not None and (config.use_state or not config.image_features)
        self.image_keys = list(config.image_features)
        self.observation_keys = self.image_keys + ([OBS_STATE] if self.uses_state else [])
        self.image_encoder = None  # one encoder shared by every camera
        self.camera_encoders = None  # or one per camera (`use_separate_rgb_encoder_per_camera`)
        if self.image_keys:
            encoders = [
                ImageEncoder(
                    tuple(config.image_features[self.image_keys[0]].shape),
                    config.spatial_softmax_num_keypoints,
                    config.image_feature_dim,
                    stages=config.image_encoder_stages,
                    pretrained_weights=None if _LOADING_CHECKPOINT.get() else config.pretrained_backbone_weights,
                    resize_shape=config.resize_shape,
                    crop_ratio=config.crop_ratio,
                    crop_is_random=config.crop_is_random,
                )
                for _ in (self.image_keys if config.use_separate_rgb_encoder_per_camera else self.image_keys[:1])
            ]
            if config.use_separate_rgb_encoder_per_camera:
                self.camera_encoders = nn.ModuleList(encoders)
            else:
                self.image_encoder = encoders[0]
            warn_of_emulated_bfloat16(config.use_amp, config.device)
        self.feature_dim = len(self.image_keys) * config.image_feature_dim + (
            config.robot_state_feature.shape[0] if self.uses_state else 0
        )
        self.vector_field = MLPVectorField(
            state_dim=config.horizon * self.action_dim,
            condition_dim=2 * self.feature_dim + 1,
            hidden_dim=config.hidden_dim,
            num_layers=config.num_layers,
        )

    def encode_observations(
        self,
        frames: dict[str, Tensor],
        perturb: bool = False,
        generator: torch.Generator | None = None,
        images_encoded: bool = False,
    ) -> Tensor:
        """Features (..., F) of frames given as {key: (..., *feature_shape)}; `perturb` adds the state noise.

        images_encoded: the image entries already hold their `image_encoder` features (..., image_feature_dim).
        """
        parts = [
            frames[key] if images_encoded else self.encode_images(key, frames[key], generator)
            for key in self.image_keys
        ]
        if self.uses_state:
            parts.append(self.perturb_states(frames[OBS_STATE], generator) if perturb else frames[OBS_STATE])
        if len(parts) == 1:
            return parts[0]
        leading = torch.broadcast_shapes(*(part.shape[:-1] for part in parts))
        return torch.cat([part.expand(*leading, part.shape[-1]) for part in parts], dim=-1)

    def encode_images(self, key: str, images: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Features (..., image_feature_dim) of one camera's frames (..., 3, H, W), by its encoder."""
        encoder = (
            self.image_encoder if self.camera_encoders is None else self.camera_encoders[self.image_keys.index(key)]
        )
        dtype = encoder_autocast_dtype(self.config.image_encoder_dtype, images.device)
        if dtype is None:
            return encoder(images, generator)
        # The trunk in bfloat16; the encoder's keypoints and head leave autocast themselves (`ImageEncoder.forward`).
        with torch.autocast(images.device.type, dtype=dtype):
            return encoder(images, generator)

    def perturb_states(self, states: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Observed states moved by `state_noise_std` along the manifold, so the policy learns to steer back."""
        if self.config.state_noise_std == 0:
            return states
        noise = torch.randn(states.shape, device=states.device, dtype=states.dtype, generator=generator)
        manifold = self.action_space.manifold
        noise = manifold.proju(states, self.config.state_noise_std * noise)
        return manifold.expmap(states, noise)

    def observation_vector(self, reference: Tensor, context: Tensor, gap: Tensor) -> Tensor:
        """The observation vector o = [reference, context, gap / context_window] (B, condition_dim) the field is
        conditioned on, from the features (B, F) of the reference and the context observation and their gap (B,)."""
        gap_feature = (gap.float() / self.config.context_window).unsqueeze(-1)
        return torch.cat([reference, context, gap_feature], dim=-1)

    def embed_observation_vector(self, reference: Tensor, context: Tensor, gap: Tensor) -> Tensor:
        """The observation vector (`observation_vector`) through the field's first layer (B, hidden_dim)."""
        return self.vector_field.embed_condition(self.observation_vector(reference, context, gap))

    def velocity(self, x: Tensor, t: Tensor, observation_embedding: Tensor) -> Tensor:
        """The field at chunks x (N, horizon, D) and times t (N,), projected onto the tangent space at x."""
        raw = self.vector_field(x.flatten(1), t.unsqueeze(-1), observation_embedding).view_as(x)
        return self.action_space.manifold.proju(x, raw)

    def encodes_whole_window(self, window_length: int) -> bool:
        """Whether training encodes all `window_length` frames of a window rather than only those in use."""
        frames_in_use = self.config.references_per_sample * (1 + self.config.samples_per_reference)
        return bool(self.image_keys) and window_length < frames_in_use

    def compute_loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """Riemannian CFM loss on the samples of a batch of windows (`training_samples`), averaged over the valid
        (reference, draw, chunk step) entries. Draws, in this order: the context gaps, the state noise of the context
        and then of the reference observations, the base samples and the flow times."""
        # The encoder sees each image once: the frames in use (a reference and a context frame per draw) or, when
        # they outnumber the window's frames (many references per window), every frame of the window.
        images_encoded = self.encodes_whole_window(batch[f"{self.observation_keys[0]}_is_pad"].shape[1])
        samples = build_training_samples(
            batch,
            self.config,
            self.observation_keys,
            generator,
            (lambda key, images: self.encode_images(key, images, generator)) if images_encoded else None,
        )
        # Each draw gets its own state noise.
        context = self.encode_observations(
            samples.context, perturb=True, generator=generator, images_encoded=images_encoded
        )  # (B, R, K, F)
        reference = self.encode_observations(
            samples.reference, perturb=True, generator=generator, images_encoded=images_encoded
        ).expand_as(context)
        num_samples = samples.gap.shape[0]
        # Mixed precision is for the image encoder: the flow on the manifold stays in float32.
        with torch.autocast(samples.gap.device.type, enabled=False):
            embedding = self.embed_observation_vector(
                reference.reshape(num_samples, -1), context.reshape(num_samples, -1), samples.gap
            )
            return flow_matching_loss(
                lambda xt, t: self.velocity(xt, t, embedding),
                self.action_space,
                samples.target,
                samples.mask,
                generator,
            )

    def sample_base(self, batch_size: int, like: Tensor) -> Tensor:
        """Base samples (batch_size, action_dim) at the sampling temperature, on the device and dtype of `like`."""
        compiled = self.config.compiled_sampler and runs_compiled(like)
        return self.action_space.base_distribution.sample(
            (batch_size,),
            temperature=self.config.sampling_temperature,
            device=like.device,
            dtype=like.dtype,
            compiled_points=base_points_compiled if compiled else None,
        )

    def generate_actions(
        self,
        reference: Tensor,
        context: Tensor,
        gap: Tensor,
        noise: Tensor | None = None,
        return_trajectory: bool = False,
    ) -> Tensor:
        """Integrate the field from a base sample to an action chunk (B, horizon, action_dim).

        noise: an optional base sample (B, action_dim) on the manifold, copied into every slot of the chunk.
        return_trajectory: return the chunks at every solver step, (ode_steps + 1, B, horizon, action_dim), from the
            base sample to the actions (fixed-step solvers only): the learned flow, as drawn in the paper's Fig. 1.
        """
        batch_size = reference.shape[0]
        if noise is None:
            noise = self.sample_base(batch_size, reference)
        x0 = noise.unsqueeze(1).expand(-1, self.config.horizon, -1)  # a view: a repeat costs several operations
        return self.sample_chunk(x0, self.observation_vector(reference, context, gap), return_trajectory)

    def sample_chunk(self, x0: Tensor, observation: Tensor, return_trajectory: bool = False) -> Tensor:
        """The chunk (B, horizon, action_dim) the flow takes the base chunk x0 (B, horizon, action_dim) to, for the
        observation vector (B, condition_dim) (`observation_vector`); or its trajectory (`generate_actions`)."""
        # The solver hands its time grid to the field, which prepares its time-dependent terms for it.
        compiled = self.config.compiled_sampler and compiled_solve_applies(x0, self.config.ode_solver)
        return self.action_space.sample_flow(
            lambda times: self.vector_field.condition_on(observation, times),
            x0,
            self.config,
            return_trajectory,
            solve_compiled if compiled else None,
        )

    def reference_sample_chunk(self, x0: Tensor, observation: Tensor, return_trajectory: bool = False) -> Tensor:
        """`sample_chunk` by the general solver (`ode_solvers.solve_flow`) on the field's training forward
        (`velocity`) and geoopt's manifold: the reference that the sampler is tested and timed against."""
        cfg = self.config
        manifold = self.action_space.manifold
        embedding = self.vector_field.embed_condition(observation)

        def field(t, x: Tensor) -> Tensor:
            return self.velocity(x, torch.full(x.shape[:1], float(t), device=x.device, dtype=x.dtype), embedding)

        solver = (cfg.ode_solver, cfg.ode_steps, cfg.ode_atol, cfg.ode_rtol)
        return manifold.projx(solve_flow(field, x0, manifold, *solver, return_trajectory=return_trajectory))
