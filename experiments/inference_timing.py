"""Inference time per prediction step, measured the same way for any LeRobot policy.

One prediction step is one call of `policy.predict_action_chunk`, the call `select_action` makes every
`n_action_steps` environment steps; it includes whatever the policy does with the latest observation there (RFMP
appends it to its history and encodes it; LeRobot's diffusion policy stacks its observation queues and encodes the
images). The pre- and post-processors (normalization) are not timed: they are the same few tensor operations for
every policy.
"""

import time
from collections.abc import Collection
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_IMAGES
from torch import Tensor

# How `time_replans` continues a chunk: the rows of the last chunk not yet executed, as LeRobot's real-time chunking
# engine passes them, and the rows executed while the next one is computed.
CONTINUED_LEFT_OVER_START = 4
CONTINUED_DELAY = 2


@dataclass
class InferenceTiming:
    """Wall-clock milliseconds per `predict_action_chunk` call.

    Args:
        median_ms: Median over the timed calls.
        p90_ms: 90th percentile (linear interpolation between order statistics, `numpy.percentile`).
        mean_ms: Mean over the timed calls.
        min_ms: Fastest timed call.
        warmup: Untimed calls made before timing (after the history was filled).
        repeats: Number of timed calls.
        times_ms: Every timed call, in order.
    """

    median_ms: float
    p90_ms: float
    mean_ms: float
    min_ms: float
    warmup: int
    repeats: int
    times_ms: list[float] = field(repr=False)

    def to_dict(self) -> dict:
        return asdict(self)


def history_length(policy: PreTrainedPolicy) -> int:
    """Observations a policy keeps before it predicts from a full history: `n_obs_steps` for LeRobot's policies, and
    `context_window + 1` for RFMP (the reference frame and its context window)."""
    config = policy.config
    return max(int(getattr(config, "n_obs_steps", 1)), int(getattr(config, "context_window", 0)) + 1)


def _chunk_input(policy: PreTrainedPolicy, observation: dict[str, Tensor]) -> dict[str, Tensor]:
    """The batch `select_action` hands to `predict_action_chunk` when it replans."""
    batch = dict(observation)
    image_keys = list(getattr(policy.config, "image_features", None) or {})
    if image_keys and OBS_IMAGES not in batch:
        # LeRobot's policies with cameras (diffusion among them) stack the views under "observation.images" in
        # `select_action` before they queue the observation and predict; pass the same batch.
        batch[OBS_IMAGES] = torch.stack([batch[key] for key in image_keys], dim=-4)
    return batch


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _prepared_batch(policy: PreTrainedPolicy, observation: dict[str, Tensor], warmup: int) -> dict[str, Tensor]:
    """Eval mode, reset, the observation history filled with `select_action` (`history_length` frames) and `warmup`
    untimed calls, under the caller's `torch.inference_mode`; the batch each timed call gets (a copy of it)."""
    batch_sizes = {value.shape[0] for value in observation.values() if isinstance(value, Tensor)}
    if batch_sizes != {1}:
        raise ValueError(f"The observation must have batch size 1. Got batch sizes {sorted(batch_sizes)}.")
    policy.eval()
    policy.reset()
    for _ in range(history_length(policy)):
        policy.select_action(dict(observation))
    batch = _chunk_input(policy, observation)
    for _ in range(warmup):
        policy.predict_action_chunk(dict(batch))
    return batch


def _timed_call(policy: PreTrainedPolicy, batch: dict[str, Tensor], device: torch.device, **arguments) -> float:
    """Milliseconds of one `predict_action_chunk` call (bracketed by `torch.cuda.synchronize` on CUDA)."""
    call_batch = dict(batch)
    _synchronize(device)
    start = time.perf_counter()
    policy.predict_action_chunk(call_batch, **arguments)
    _synchronize(device)
    return 1000.0 * (time.perf_counter() - start)


def _device(observation: dict[str, Tensor]) -> torch.device:
    return next(value.device for value in observation.values() if isinstance(value, Tensor))


def time_action_chunks(
    policy: PreTrainedPolicy,
    observation: dict[str, Tensor],
    warmup: int = 5,
    repeats: int = 50,
    min_repeats: int = 3,
    max_seconds: float | None = None,
) -> InferenceTiming:
    """Time `policy.predict_action_chunk` at batch size 1 under `torch.inference_mode`.

    The policy is put in eval mode and reset, then fed `history_length(policy)` frames with `select_action` so that
    its observation history (queues) is full, as in the middle of an episode (this runs at least one prediction,
    which warms up too). Then `warmup` untimed calls, then up
    to `repeats` timed calls of `predict_action_chunk` (each one bracketed by `torch.cuda.synchronize` on CUDA). With
    `max_seconds`, timing stops once the timed calls have taken that long in total and at least `min_repeats` were
    made (for policies that take seconds per chunk).

    observation: one frame as the policy's pre-processor delivers it, on the policy's device, batch size 1:
        {"observation.state": (1, state_dim), "observation.image": (1, 3, H, W), ...}.
    """
    if warmup < 0 or repeats < 1 or not 1 <= min_repeats <= repeats:
        raise ValueError(
            f"Need warmup >= 0 and 1 <= min_repeats <= repeats. Got warmup={warmup}, repeats={repeats}, "
            f"min_repeats={min_repeats}."
        )
    times_ms: list[float] = []
    device, total_ms = _device(observation), 0.0
    with torch.inference_mode():
        batch = _prepared_batch(policy, observation, warmup)
        for _ in range(repeats):
            times_ms.append(_timed_call(policy, batch, device))
            total_ms += times_ms[-1]
            if max_seconds is not None and total_ms >= 1000.0 * max_seconds and len(times_ms) >= min_repeats:
                break
    return _summary(times_ms, warmup)


def time_replans(
    policies: dict[str, tuple[PreTrainedPolicy, dict[str, Tensor]]],
    rounds: int = 50,
    warmup: int = 5,
    continued: Collection[str] = (),
) -> dict[str, InferenceTiming]:
    """Time several policies' replans (`predict_action_chunk`) in turns, each on its own observation
    (`time_action_chunks`'s preparation, then `warmup` untimed calls): in each of `rounds` rounds every policy makes one
    untimed call, so that its weights are back in the caches after the others' calls, then one timed call. All of them
    are then timed over the same minutes, under the same load and CPU clock: on a shared machine these drift over
    seconds to minutes, and a ratio of timings made one after the other moves with them.

    Args:
        policies: name -> (policy, one frame as for `time_action_chunks`).
        rounds: Timed calls per policy.
        warmup: Untimed calls per policy after its preparation.
        continued: The names of policies that replan as under real-time chunking: every call continues the left-over
            of the chunk of the last untimed preparation call (its rows from `CONTINUED_LEFT_OVER_START` on) with
            an inference delay of `CONTINUED_DELAY` (the policy must support it: `supports_rtc`).
    """
    if rounds < 1 or warmup < 0:
        raise ValueError(f"Need rounds >= 1 and warmup >= 0. Got rounds={rounds}, warmup={warmup}.")
    times_ms: dict[str, list[float]] = {name: [] for name in policies}
    devices = {name: _device(frame) for name, (_, frame) in policies.items()}
    with torch.inference_mode():
        batches = {name: _prepared_batch(policy, frame, warmup) for name, (policy, frame) in policies.items()}
        arguments = {name: {} for name in policies}
        for name in continued:
            chunk = policies[name][0].predict_action_chunk(dict(batches[name]))
            arguments[name] = {
                "inference_delay": CONTINUED_DELAY,
                "prev_chunk_left_over": chunk[0, CONTINUED_LEFT_OVER_START:],
            }
        for _ in range(rounds):
            for name, (policy, _) in policies.items():
                policy.predict_action_chunk(dict(batches[name]), **arguments[name])
                times_ms[name].append(_timed_call(policy, batches[name], devices[name], **arguments[name]))
    return {name: _summary(times, warmup) for name, times in times_ms.items()}


def _summary(times_ms: list[float], warmup: int) -> InferenceTiming:
    times = np.asarray(times_ms)
    return InferenceTiming(
        median_ms=float(np.median(times)),
        p90_ms=float(np.percentile(times, 90)),
        mean_ms=float(times.mean()),
        min_ms=float(times.min()),
        warmup=warmup,
        repeats=len(times_ms),
        times_ms=times_ms,
    )
