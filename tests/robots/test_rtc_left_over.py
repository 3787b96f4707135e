"""Which control step LeRobot's RTC engine's left-over starts at, frame by frame through the real engine
(`lerobot.rollout.inference.rtc.RTCInferenceEngine` with its `ActionQueue`) on the simulated LASA robot, driven by a
loop that keeps `lerobot-rollout`'s order (`BaseStrategy.run`: read the robot, publish the observation, take the
next action, send it, sleep out the period).

The policy is a clock: row i of the chunk it computes from the observation of step k is the position (k + i, 1), the
action LeRobot's contract plans for step k + i, so every action and every left-over row names the step it was
planned for. The loop stamps each observation with its step (`observation.step`, as LeRobot's async client stamps
its observations) and records what it sent."""

import math
import time

import lerobot.rollout.inference.rtc as rtc_engine
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.rtc.action_queue import ActionQueue
from lerobot.policies.rtc.configuration_rtc import RTCConfig
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.rollout.robot_wrapper import ThreadSafeRobot
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy
from lerobot_rfmp.robots import LasaRobot, LasaRobotConfig
from lerobot_rfmp.robots.rtc_left_over import ObservationStepActionQueue, use_observation_step_left_over

FPS = 25  # a period several times the inference thread's polling interval (`_RTC_IDLE_SLEEP_S` in LeRobot's engine)
HORIZON, QUEUE_THRESHOLD = 16, 8
STEPS = 75
STEP_KEY = "observation.step"


class ClockPolicy:
    """Row i of a chunk from the observation of step k is (k + i, 1); takes `periods` control periods per chunk and
    keeps each call's (k, inference_delay, left-over)."""

    def __init__(self, periods: float):
        self.periods = periods
        self.calls: list[tuple[int, int, torch.Tensor | None]] = []

    def reset(self) -> None:
        self.calls.clear()

    def predict_action_chunk(self, batch, inference_delay=0, prev_chunk_left_over=None):
        step = int(batch[STEP_KEY].flatten()[0])
        time.sleep(self.periods / FPS)
        left_over = None if prev_chunk_left_over is None else prev_chunk_left_over.clone()
        self.calls.append((step, inference_delay, left_over))
        planned = torch.arange(step, step + HORIZON, dtype=torch.float32)
        return torch.stack([planned, torch.ones(HORIZON)], dim=-1)[None]


class RecordedRFMP:
    """An (untrained) RFMP policy on R^2 that keeps each call's (k, inference_delay, chunk)."""

    def __init__(self):
        torch.manual_seed(0)
        features = {"input_features": {OBS_STATE: PolicyFeature(FeatureType.STATE, (2,))}}
        features["output_features"] = {ACTION: PolicyFeature(FeatureType.ACTION, (2,))}
        config = RFMPConfig(manifold="euclidean", device="cpu", context_window=8, references_per_sample=4, **features)
        self.policy = RFMPPolicy(config).eval()
        self.calls: list[tuple[int, int, torch.Tensor]] = []

    def reset(self) -> None:
        self.policy.reset()
        self.calls.clear()

    def predict_action_chunk(self, batch, inference_delay=0, prev_chunk_left_over=None):
        chunk = self.policy.predict_action_chunk(
            {OBS_STATE: batch[OBS_STATE]}, inference_delay=inference_delay, prev_chunk_left_over=prev_chunk_left_over
        )
        self.calls.append((int(batch[STEP_KEY].flatten()[0]), inference_delay, chunk[0].clone()))
        return chunk


def run_engine(tmp_path, policy) -> dict[int, torch.Tensor]:
    """`STEPS` control steps of the RTC engine with `policy` on the robot (R^2): the action sent at each step."""
    robot = LasaRobot(LasaRobotConfig(variant="euclidean", calibration_dir=tmp_path))
    robot.connect()
    keys = list(robot.observation_features)
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (len(keys),), "names": keys},
        STEP_KEY: {"dtype": "float32", "shape": (1,), "names": ["step"]},
    }
    engine = rtc_engine.RTCInferenceEngine(
        policy=policy,
        preprocessor=PolicyProcessorPipeline(steps=[]),
        postprocessor=PolicyProcessorPipeline(
            steps=[], to_transition=policy_action_to_transition, to_output=transition_to_policy_action
        ),
        robot_wrapper=ThreadSafeRobot(robot),
        rtc_config=RTCConfig(enabled=True, execution_horizon=HORIZON),
        hw_features=features,
        task="",
        fps=FPS,
        device="cpu",
        rtc_queue_threshold=QUEUE_THRESHOLD,
    )
    sent: dict[int, torch.Tensor] = {}
    engine.start()
    engine.resume()
    try:
        for step in range(STEPS):
            start = time.perf_counter()
            observation = {**robot.get_observation(), "step": float(step)}
            engine.notify_observation(observation)
            action = engine.get_action(None)
            if action is not None:
                robot.send_action(dict(zip(keys, action.tolist(), strict=True)))
                sent[step] = action
            time.sleep(max(0.0, 1 / FPS - (time.perf_counter() - start)))
    finally:
        engine.stop()
        robot.disconnect()
    return sent


def left_over_offsets(policy: ClockPolicy) -> list[int]:
    """Per chunk with a left-over: the step its row 0 was planned for, less the step of the chunk's observation."""
    return [int(left_over[0, 0]) - step for step, _, left_over in policy.calls if left_over is not None]


def share(values: list, value) -> float:
    return sum(v == value for v in values) / len(values)


def test_the_aligned_queue_hands_the_left_over_from_the_action_taken_last():
    config = RTCConfig(enabled=True, execution_horizon=HORIZON)
    lerobot_queue, aligned = ActionQueue(config), ObservationStepActionQueue(config)
    chunk = torch.arange(10.0).view(5, 2)
    assert aligned.get_left_over() is None and aligned.get_processed_left_over() is None
    aligned.merge(chunk, 10 * chunk, real_delay=1)
    assert torch.equal(aligned.get_left_over(), chunk[1:]), "nothing taken yet: the queue as it is"
    for queue in (lerobot_queue, aligned):
        queue.merge(chunk, 10 * chunk, real_delay=1)
        torch.testing.assert_close(queue.get(), 10 * chunk[1])
    assert torch.equal(lerobot_queue.get_left_over(), chunk[2:])
    assert torch.equal(aligned.get_left_over(), chunk[1:])
    assert torch.equal(aligned.get_processed_left_over(), 10 * chunk[1:])
    # A merge right after a step took its action leaves none of it in the new queue: it comes from the old one.
    new = chunk + 100
    aligned.merge(new, 10 * new, real_delay=2)
    assert torch.equal(aligned.get_left_over(), torch.cat([chunk[1:2], new[2:]]))
    assert torch.equal(aligned.get_processed_left_over(), 10 * torch.cat([chunk[1:2], new[2:]]))
    aligned.clear()
    aligned.merge(new, 10 * new, real_delay=2)
    assert torch.equal(aligned.get_left_over(), new[2:]), "a new episode starts afresh"


def test_the_engine_builds_the_aligned_queue(monkeypatch):
    monkeypatch.setattr(rtc_engine, "ActionQueue", ActionQueue)
    use_observation_step_left_over()
    assert rtc_engine.ActionQueue is ObservationStepActionQueue


@pytest.mark.slow
@pytest.mark.parametrize("periods", [0.25, 1.25])
@pytest.mark.parametrize("queue_class,offset", [(ActionQueue, 1), (ObservationStepActionQueue, 0)])
def test_lerobots_engine_starts_its_left_over_one_step_after_the_observation(
    queue_class, offset, periods, tmp_path, monkeypatch
):
    """LeRobot's queue hands a left-over whose row 0 was planned for the step after the observation's (row 1 of the
    new chunk), while the engine executes each new chunk's row i at step k + i (its delay counts the observation's
    own step): a policy that keeps LeRobot's contract (`RTCProcessor`: row i of the left-over guides row i) follows
    the old plan one step ahead. `ObservationStepActionQueue` hands the left-over from the observation's step on."""
    monkeypatch.setattr(rtc_engine, "ActionQueue", ActionQueue)
    if queue_class is ObservationStepActionQueue:
        use_observation_step_left_over()
    policy = ClockPolicy(periods)
    sent = run_engine(tmp_path, policy)
    offsets = left_over_offsets(policy)
    assert len(offsets) >= 5, "the engine merged too few chunks to tell"
    # Two threads on a shared CPU: a step may fall between the engine's reads of the observation and the queue.
    assert share(offsets, offset) >= 0.8, offsets
    # Every left-over is the plan of consecutive steps, padded with zeros to the execution horizon.
    for _, _, left_over in policy.calls[1:]:
        planned = left_over[left_over[:, 1] != 0, 0]
        assert torch.equal(planned, planned[0] + torch.arange(len(planned)))
    # The engine drops the rows before the step the chunk arrives at: each step sends the action planned for it.
    assert share([int(action[0]) - step for step, action in sent.items()], 0) >= 0.8, sent
    # The delay counts the observation's own step and the steps executed during inference.
    assert share([delay for _, delay, _ in policy.calls[1:]], math.ceil(periods)) >= 0.8, policy.calls


@pytest.mark.slow
@pytest.mark.parametrize("queue_class,aligned", [(ActionQueue, False), (ObservationStepActionQueue, True)])
def test_rfmps_rows_executed_during_inference_are_the_actions_sent_with_the_aligned_left_over(
    queue_class, aligned, tmp_path, monkeypatch
):
    """RFMP keeps LeRobot's contract: rows 0 to d - 1 of a new chunk become the left-over's. Through the aligned
    queue they are the actions the robot was sent at steps k to k + d - 1; through LeRobot's they are those of the
    steps after."""
    monkeypatch.setattr(rtc_engine, "ActionQueue", queue_class)
    policy = RecordedRFMP()
    sent = run_engine(tmp_path, policy)
    matches = [
        torch.allclose(chunk[:delay], torch.stack([sent[step + i] for i in range(delay)]))
        for step, delay, chunk in policy.calls[1:]
        if all(step + i in sent for i in range(delay))
    ]
    assert len(matches) >= 5, "the engine merged too few chunks to tell"
    assert share(matches, aligned) >= 0.8, matches
