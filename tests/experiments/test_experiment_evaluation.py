"""`experiments.evaluation`, the rollout evaluation that the main job and the reproduction share, with
a policy that replays the demonstrations instead of a trained checkpoint."""

import numpy as np
import pytest
import torch

import experiments.rollouts
from experiments import main_job
from experiments.evaluation import evaluate_rollouts
from experiments.rollouts import LoadedPolicy
from lerobot_rfmp.lasa import load_demonstrations


class ReplayDemonstrations:
    """Episode i of a batch moves along demonstration i mod n_demos, one step per call, then rests at its end."""

    def __init__(self, positions: np.ndarray):
        self.positions = positions
        self.steps = 0

    def reset(self) -> None:
        self.steps = 0

    def select_action(self, batch: dict) -> torch.Tensor:
        self.steps += 1
        n_episodes = batch["observation.state"].shape[0]
        step = min(self.steps, self.positions.shape[1] - 1)
        return torch.as_tensor(self.positions[np.arange(n_episodes) % len(self.positions), step])


def replaying(shape: str, variant: str) -> LoadedPolicy:
    positions = load_demonstrations(shape, variant).positions
    return LoadedPolicy(ReplayDemonstrations(positions), preprocessor=lambda x: x, postprocessor=lambda a: a)


@pytest.mark.parametrize("variant", ["euclidean", "sphere"])
def test_replayed_demonstrations_are_measured_as_perfect(variant):
    demonstrations = load_demonstrations("Sshape", variant)
    starts = {"demo": [0, 1], "random": [10_000]}
    evaluated = evaluate_rollouts(replaying("Sshape", variant), demonstrations, starts)
    assert set(evaluated) == {"demo", "random"}
    for start, seeds in starts.items():
        result = evaluated[start]
        assert set(result) == {"paths", "is_success", "metrics", "select_action_ms_mean"}
        assert len(result["paths"]) == len(result["metrics"]) == len(seeds)
        assert result["select_action_ms_mean"] > 0
        assert all(m["fraction_on_manifold"] == 1.0 and np.isfinite(m["ldlj"]) for m in result["metrics"])
    demo = evaluated["demo"]
    assert demo["is_success"] == [True, True]
    assert max(m["dtwd"] for m in demo["metrics"]) < 1e-3
    np.testing.assert_allclose(demo["paths"][1][0], demonstrations.positions[1, 0], atol=1e-6)


def test_main_job_summarizes_the_shared_evaluation_in_its_metrics_keys(monkeypatch):
    monkeypatch.setattr(experiments.rollouts, "load_policy", lambda checkpoint: replaying("Sshape", "euclidean"))
    rollouts = main_job.measure_rollouts("unused", "Sshape", "euclidean")
    assert set(rollouts) == {"demo", "random"}
    for start, n_episodes in (("demo", 7), ("random", main_job.RANDOM_STARTS)):
        assert set(rollouts[start]) == {"paths", "dtwd_mean", "dtwd_median", "pc_success", "select_action_ms_mean"}
        assert len(rollouts[start]["paths"]) == n_episodes
    assert rollouts["demo"]["pc_success"] == 100.0 and rollouts["demo"]["dtwd_median"] < 1e-3
