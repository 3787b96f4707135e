"""Chunk continuation and real-time chunking (RTC): what the policy has sent and still plans to send, and how each
new chunk continues it on the manifold (the math: `lerobot_rfmp.geometry.chunk_continuation`).

Two callers feed it. `RFMPPolicy.select_action` executes the first `n_action_steps` rows of each chunk: the next
chunk continues the actions sent (`sent`) and the rows planned after them (`continue_queue`). A real-time chunking
client (LeRobot's RTC engine, a user's loop) calls `predict_action_chunk(batch, inference_delay=d,
prev_chunk_left_over=L)` with LeRobot's contract (`lerobot.policies.rtc.RTCProcessor`): row i of L is planned for
the same control step as row i of the new chunk, whose row 0 is the observation's own step, and rows 0 to d - 1 are
executed before the chunk arrives (`continue_left_over`). A client that counts otherwise aligns its left-over before
it calls (LeRobot 0.6.1's engine: `lerobot_rfmp.robots.rtc_left_over`).
"""

import functools
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from lerobot_rfmp.geometry.action_space import ChunkGeometry
from lerobot_rfmp.geometry.chunk_continuation import blend_toward, prefix_weights, refit_operator, smooth_chunk
from lerobot_rfmp.policy.compiled_sampler import continue_compiled, largest_difference, runs_compiled


class _Plan(NamedTuple):
    """How a chunk continues the previous plan in one situation (`_plan`)."""

    pinned: int
    """The first rows that become the left-over's (executed during inference)."""
    blend_weights: Tensor | None
    """The previous plan's weight per left-over row, or None without a left-over."""
    refit: "_Refit | None"
    """The refit, or None without one."""
    fit: Tensor | None
    """The refit's linear map (`refit_operator`), or None without a refit."""
    arrays: tuple[np.ndarray | None, np.ndarray | None]
    """The blend weights and the refit's map as the compiled continuation reads them (views)."""


class _Refit(NamedTuple):
    """A chunk's refit: the number of points it continues, then `smooth_chunk`'s arguments after the chunk, its
    anchor and those points."""

    num_known: int
    steps: tuple[int, ...]
    weights: tuple[float, ...]
    degree: int
    fixed_rows: int
    jerk_weight: float


@dataclass(frozen=True)
class ContinuationSettings:
    """How a new chunk continues the previous plan (the config's fields, read at every chunk: they may change).

    Args:
        schedule: `continuation_schedule`, RTC's soft mask of the previous plan's weight per row.
        degree: `smoothing_degree`, of the polynomial refit; None: no refit.
        past_steps: `smoothing_past_steps`, the executed actions the refit continues.
        past_weight: `smoothing_past_weight`, of each executed action's squared error in the refit.
        jerk_weight: `smoothing_jerk_weight`, of the fitted motion's squared third differences.
        long_delay_past_steps: The most points the refit continues at delays longer than `past_steps`: every point
            it continues there is the old plan, planned before the last observation's effect, and a fit through more
            of it followed the old plan's extrapolation and diverged (docs/smooth-motions.md as of commit f2accf4).
        covered_jerk_weight: The jerk weight at such a delay that covers the whole left-over (no row of the old plan
            beyond the rows executed during inference): with the penalty the fit diverged there, while left-over rows
            remain after the delay it keeps the switch smooth (`jerk_weight`).
    """

    schedule: str
    degree: int | None
    past_steps: int
    past_weight: float
    jerk_weight: float
    long_delay_past_steps: int = 2
    covered_jerk_weight: float = 0.0

    @classmethod
    def from_config(cls, config) -> "ContinuationSettings":
        """The settings of an `RFMPConfig`."""
        return cls(
            schedule=config.continuation_schedule,
            degree=config.smoothing_degree,
            past_steps=config.smoothing_past_steps,
            past_weight=config.smoothing_past_weight,
            jerk_weight=config.smoothing_jerk_weight,
        )

    def refit_at(self, delay: int, covers_left_over: bool) -> tuple[int, float]:
        """The refit's settings at a delay.

        Args:
            delay: The rows 0 to `delay` - 1 executed during inference.
            covers_left_over: Whether those rows are all the left-over's.

        Returns:
            The executed points the refit continues and its jerk weight.
        """
        if delay <= self.past_steps:
            return self.past_steps, self.jerk_weight
        jerk_weight = self.covered_jerk_weight if covers_left_over else self.jerk_weight
        return min(self.past_steps, self.long_delay_past_steps), jerk_weight


class ChunkContinuation:
    """The state of one episode's continuation (`reset` at its start) and the continuation of each new chunk.

    Args:
        manifold: The action manifold's maps (`expmap`, `logmap`: a geoopt manifold or the action space's
            `ChunkGeometry`).
        config: The policy's `RFMPConfig`, whose continuation settings are read at every chunk; with
            `compiled_sampler`, chunks on a `ChunkGeometry` that compiled code takes (`compiled_sampler.runs_compiled`)
            are continued by one compiled function (`compiled_sampler.continue_compiled`).
        check: Called with each continued chunk before it is kept; returns it (the policy's check that it is finite
            and on the manifold, which raises otherwise).
    """

    def __init__(self, manifold, config, check: Callable[[Tensor], Tensor]):
        self.manifold = manifold
        self.config = config
        self.check = check
        self.reset()

    def reset(self) -> None:
        """Forget the episode's motion."""
        # What `select_action` has sent (the last `smoothing_past_steps`) and still plans to send.
        self.executed: deque[Tensor] = deque(maxlen=max(1, self.config.smoothing_past_steps))
        self._planned_tail: Tensor | None = None
        self.last_chunk: Tensor | None = None
        """The last chunk `continue_left_over` returned."""

    def sent(self, action: Tensor) -> None:
        """Record the action (B, D) `select_action` sends."""
        self.executed.append(action)

    def continue_queue(self, chunk: Tensor, executed_rows: int, start_of_motion: Callable[[], list[Tensor]]) -> Tensor:
        """The new chunk (B, horizon, D) of `select_action` continuing the actions sent and the rows planned after
        them, checked and kept.

        Args:
            chunk: The sampled chunk (B, horizon, D).
            executed_rows: Its first rows that will be sent (`n_action_steps`); the rows after them are the plan the
                next chunk continues.
            start_of_motion: Gives what the episode's first chunk continues (the observed state, or nothing).
        """
        executed = _stacked(list(self.executed) or start_of_motion(), chunk)
        chunk = self.check(self._continue(chunk, self._planned_tail, 0, executed))
        self._planned_tail = chunk[:, executed_rows:]
        return chunk

    def continue_left_over(
        self, chunk: Tensor, left_over: Tensor | None, delay: int, start_of_motion: Callable[[], list[Tensor]]
    ) -> Tensor:
        """The new chunk (B, horizon, D) of a real-time chunking client continuing its left-over, checked and kept
        as `last_chunk`.

        The refit continues the motion executed so far: the rows of the last chunk returned that were sent before
        the left-over (where the left-over is that chunk's end), then the left-over's first `delay` rows.

        Args:
            chunk: The sampled chunk (B, horizon, D).
            left_over: The previous plan's rows not yet executed (B, L, D), row i planned for the step of the chunk's
                row i; None: nothing to continue.
            delay: The rows executed before the chunk arrives: they become the left-over's.
            start_of_motion: Gives what the episode's first chunk continues without a left-over (the observed
                state, or nothing).
        """
        if left_over is None:
            executed = _stacked(start_of_motion() if self.last_chunk is None else [], chunk)
        else:
            executed = self._rows_sent_before(left_over)
        self.last_chunk = self.check(self._continue(chunk, left_over, delay, executed))
        return self.last_chunk

    def steps_since_last_chunk(self, left_over: Tensor | None) -> int:
        """Control steps from the observation of the last chunk returned to that of `left_over` (B, L, D): the rows
        of that chunk before the left-over; 1 without a left-over (consecutive calls, as `select_action` makes
        them)."""
        if left_over is None or self.last_chunk is None:
            return 1
        return max(0, self.last_chunk.shape[1] - left_over.shape[1])

    def _rows_sent_before(self, left_over: Tensor) -> Tensor:
        """The rows of the last chunk returned that were sent before `left_over` (B, L, D), the rest of it, oldest
        first: (B, n, D); none (n = 0) if `left_over` is not the end of that chunk."""
        last = self.last_chunk
        sent = 0 if last is None or last.shape[0] != left_over.shape[0] else last.shape[1] - left_over.shape[1]
        if sent < 1 or not self._largest_difference(last[:, sent:], left_over) <= 1e-6:  # NaN: never close
            return left_over[:, :0]
        return last[:, :sent]

    def _largest_difference(self, a: Tensor, b: Tensor) -> float:
        if self._compiled(a):
            return largest_difference(a, b)
        return torch.sub(a, b).abs_().amax().item()  # in three operations, not allclose's dozen

    def _continue(self, chunk: Tensor, left_over: Tensor | None, delay: int, executed: Tensor) -> Tensor:
        """The new chunk (B, horizon, D) continuing the previous plan, on the manifold.

        Its first rows move along their geodesics toward the left-over's (B, L, D) by the soft mask of the
        schedule (rows before `delay` become the left-over's); then the chunk is refitted by a polynomial, with the
        jerk penalty, through the last points of the motion executed so far: the `executed` actions (B, n, D),
        oldest first, followed by the left-over's first `delay` rows, in the tangent space at the last of those.
        """
        rows = left_over.shape[1] if left_over is not None else 0
        plan = _plan(ContinuationSettings.from_config(self.config), delay, rows, executed.shape[1], chunk.shape[1])
        pinned, refit = plan.pinned, plan.refit
        if self._compiled(chunk):
            num_known = refit.num_known if refit is not None else 0
            return continue_compiled(chunk, left_over, *plan.arrays, executed, num_known, pinned, self.manifold)
        if rows:
            blended = blend_toward(self.manifold, chunk[:, :rows], left_over, plan.blend_weights)
            chunk = torch.cat([blended, chunk[:, rows:]], 1)
        if refit is not None:
            known = torch.cat([executed, left_over[:, :pinned]], 1) if pinned else executed
            known = known[:, known.shape[1] - refit.num_known :]
            anchor = known[:, -1] if refit.num_known else chunk[:, 0]
            chunk = smooth_chunk(self.manifold, chunk, anchor, known, *refit[1:])
        if pinned:
            chunk = torch.cat([left_over[:, :pinned], chunk[:, pinned:]], dim=1)
        return chunk

    def _compiled(self, chunk: Tensor) -> bool:
        """Whether the continuation runs compiled: `compiled_sampler` on chunks it takes, on a `ChunkGeometry`."""
        return self.config.compiled_sampler and isinstance(self.manifold, ChunkGeometry) and runs_compiled(chunk)


def _stacked(actions: list[Tensor], like: Tensor) -> Tensor:
    """Actions, each (B, D), as one tensor (B, n, D); none: (B, 0, D) of the dtype and device of `like`."""
    return torch.stack(actions, dim=1) if actions else like[:, :0]


@functools.cache  # a policy meets a handful of situations
def _plan(settings: ContinuationSettings, delay: int, rows: int, num_executed: int, horizon: int) -> _Plan:
    """The continuation of a chunk of `horizon` rows after `num_executed` executed actions and a left-over of
    `rows` rows at an inference delay `delay`."""
    pinned = min(delay, rows)  # rows executed during inference
    blend_weights = prefix_weights(delay, rows, rows, settings.schedule) if rows else None
    blend_array = None if blend_weights is None else blend_weights.numpy()
    if settings.degree is None:
        return _Plan(pinned, blend_weights, None, None, (blend_array, None))
    # Only the last executed points: more would leave the fit no freedom to follow the new chunk (a cubic through
    # four pinned rows is their extrapolation).
    past_steps, jerk_weight = settings.refit_at(delay, covers_left_over=pinned == rows)
    num_known = min(past_steps, num_executed + pinned)
    steps = tuple(range(pinned + 1 - num_known, pinned + 1))  # row i of the chunk is step i + 1
    # The rows executed during inference are known: the fit follows the new rows after them.
    refit = _Refit(num_known, steps, (settings.past_weight,) * num_known, settings.degree, pinned, jerk_weight)
    fit = refit_operator(steps, refit.weights, horizon, settings.degree, pinned, jerk_weight)
    return _Plan(pinned, blend_weights, refit, fit, (blend_array, fit.numpy()))
