"""LeRobot's real-time chunking engine with the left-over it passes aligned to the new chunk (LeRobot's contract).

`predict_action_chunk(batch, inference_delay=d, prev_chunk_left_over=L)` assumes, as LeRobot's `RTCProcessor`
does, that row i of L is planned for the same control step as row i of the new chunk, whose row 0 is the action of
the observation's own step, and that rows 0 to d - 1 are executed before the chunk arrives. LeRobot 0.6.1's engine
(`lerobot-rollout --inference.type=rtc`, `lerobot.rollout.inference.rtc`) counts `inference_delay` so (ceil of the
latency in steps, which includes the observation's own step) but takes the left-over from its `ActionQueue` after
that step has taken its action: its L starts one step later, at row 1 of the new chunk (docs/rollout.md, "Which
step the left-over starts at", and `tests/robots/test_rtc_left_over.py`, which shows it frame by frame).

`ObservationStepActionQueue` is LeRobot's queue whose left-over starts with the action the current step took, and
`use_observation_step_left_over()` makes the engine build it; `python -m lerobot_rfmp.robots.rtc_left_over ARGS`
runs `lerobot-rollout ARGS` so. Every policy that keeps LeRobot's contract (RFMP, pi0, smolvla) then continues the
plan of the same steps it executes.
"""

import lerobot.rollout.inference.rtc as rtc_engine
import torch
from lerobot.policies.rtc.action_queue import ActionQueue
from torch import Tensor


class ObservationStepActionQueue(ActionQueue):
    """LeRobot's RTC `ActionQueue` whose left-over (original and processed) starts with the action taken last: the
    one the step of the engine's latest observation took (the control loop publishes the observation, then takes
    its action), which LeRobot's queue has already dropped from its left-over."""

    def __init__(self, cfg):
        super().__init__(cfg)
        # The action taken last from the queue a merge replaced (original, processed): a merge right after a step
        # took its action leaves none of it in the new queue.
        self._taken_before_merge: tuple[Tensor, Tensor] | None = None

    def clear(self) -> None:
        super().clear()
        self._taken_before_merge = None

    def _replace_actions_queue(self, original_actions: Tensor, processed_actions: Tensor, real_delay: int):
        if self.queue is not None and self.last_index > 0:
            last = self.last_index - 1
            self._taken_before_merge = (self.original_queue[last].clone(), self.queue[last].clone())
        super()._replace_actions_queue(original_actions, processed_actions, real_delay)

    def get_left_over(self) -> Tensor | None:
        with self.lock:
            return self._from_last_taken(self.original_queue, 0)

    def get_processed_left_over(self) -> Tensor | None:
        with self.lock:
            return self._from_last_taken(self.queue, 1)

    def _from_last_taken(self, actions: Tensor | None, which: int) -> Tensor | None:
        """`actions` (the original or the processed queue) from the action taken last on; `which` picks that kind
        of action of `_taken_before_merge`."""
        if actions is None:
            return None
        if self.last_index > 0:
            return actions[self.last_index - 1 :].clone()
        if self._taken_before_merge is None:  # nothing taken yet: the queue's first action is the next step's
            return actions.clone()
        return torch.cat([self._taken_before_merge[which][None], actions])


def use_observation_step_left_over() -> None:
    """Make LeRobot's RTC engine (`RTCInferenceEngine.start`, which builds the queue by the name its module imported)
    build `ObservationStepActionQueue`s in this process."""
    rtc_engine.ActionQueue = ObservationStepActionQueue


def main() -> None:
    """`lerobot-rollout` (LeRobot's own entry point, its arguments unchanged) with the aligned left-over."""
    from lerobot.scripts.lerobot_rollout import main as lerobot_rollout

    use_observation_step_left_over()
    lerobot_rollout()


if __name__ == "__main__":
    main()
