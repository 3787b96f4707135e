"""MetaWorld: task names, the expert recording, the `metaworld_state` environment, and one real record -> train ->
eval run. Skipped only where MetaWorld is not installed (the set-up installs it: it is the `metaworld` extra)."""

import json
import os
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

pytest.importorskip("metaworld", reason="MetaWorld is not installed (this package's `metaworld` extra)")

from helpers.commands import run
from helpers.measurements import assert_usage_errors, page_without_section
from lerobot.utils.constants import ACTION, OBS_STATE, SUCCESS

from experiments.metaworld import PAGE_SECTION, QUICK_BUDGET, sampling_settings
from experiments.metaworld import main as benchmark_main
from lerobot_rfmp.envs import METAWORLD_GYM_ID, MetaWorldStateEnvConfig
from lerobot_rfmp.envs.metaworld_env import BLANK_FRAME, MetaWorldStateEnv
from lerobot_rfmp.metaworld.record import RECORDING_FILE, record_metaworld
from lerobot_rfmp.metaworld.record import main as record_main
from lerobot_rfmp.metaworld.tasks import MT10_TASKS, TASK_NAMES, check_task, max_path_length
from lerobot_rfmp.policy.configuration_rfmp import SAMPLING_SETTINGS

TASK = "reach-v3"
CONFIG = Path(__file__).parents[2] / "configs" / "rfmp_metaworld.json"
BENCHMARK = Path(__file__).parents[2] / "scripts" / "benchmark_metaworld.py"


def _frames(root) -> pd.DataFrame:
    return pd.concat([pd.read_parquet(path) for path in sorted((root / "data").rglob("*.parquet"))])


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("metaworld") / "reach"
    return record_metaworld(TASK, episodes=3, root=root, seed=7)


def test_task_names():
    assert len(TASK_NAMES) == 50 and len(MT10_TASKS) == 10 and set(MT10_TASKS) <= set(TASK_NAMES)
    assert check_task(TASK) == TASK
    with pytest.raises(ValueError, match=r"Valid tasks: .*reach-v3.*Got 'reach'\. Did you mean reach-v3\?"):
        check_task("reach")
    with pytest.raises(ValueError, match="Unknown MetaWorld task"):
        MetaWorldStateEnvConfig(task="no-such-task")


def test_recorder_cli_bad_task_lists_the_valid_ones(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        record_main(["--task", "pick", "--episodes", "1", "--root", str(tmp_path / "d")])
    error = capsys.readouterr().err
    assert stop.value.code == 2 and "Unknown MetaWorld task" in error
    assert "pick-place-v3" in error and "window-close-v3" in error
    assert not (tmp_path / "d").exists()


def test_benchmark_evaluates_with_the_config_files_sampling_settings():
    settings = sampling_settings("rfmp")
    assert settings == {key: json.loads(CONFIG.read_text())["policy"][key] for key in ("ode_solver", "ode_steps")}
    assert set(settings) <= set(SAMPLING_SETTINGS) and sampling_settings("diffusion") == {}


def test_benchmark_retime_refuses_tasks_without_a_finished_run(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        benchmark_main(["--output-dir", str(tmp_path), "--tasks", TASK, "--retime"])
    assert stop.value.code == 2 and "['reach-v3'] have no result.json" in capsys.readouterr().err


def test_benchmark_refuses_a_page_without_its_section_and_a_missing_output_dir_before_any_run(tmp_path, capsys):
    page = page_without_section(tmp_path)
    cases = [
        (["--output-dir", str(tmp_path / "bench"), "--page", str(page)], "--page: The page must hold the section"),
        (["--policies", "srfmp"], "--output-dir are required"),
    ]
    assert_usage_errors(benchmark_main, cases, capsys)
    assert not (tmp_path / "bench").exists()


def test_recording_is_reproducible(recording, tmp_path):
    again = record_metaworld(TASK, episodes=3, root=tmp_path / "again", seed=7)
    first, second = _frames(recording.root), _frames(again.root)
    for key in (OBS_STATE, ACTION, SUCCESS):
        np.testing.assert_array_equal(np.stack(first[key]), np.stack(second[key]))
    assert recording.to_json() == again.to_json() == json.loads((again.root / "meta" / RECORDING_FILE).read_text())
    assert recording.episode_seeds == [7, 8, 9] and recording.dropped_seeds == []


def test_recording_contents(recording):
    frames = _frames(recording.root)
    info = json.loads((recording.root / "meta" / "info.json").read_text())
    assert info["fps"] == 80 and info["total_episodes"] == 3 and info["total_frames"] == recording.frames
    assert info["features"][OBS_STATE]["shape"] == [39] and info["features"][ACTION]["shape"] == [4]
    assert info["features"][ACTION]["info"]["manifold"] == "euclidean"
    actions = np.stack(frames[ACTION])
    assert actions.min() >= -1 and actions.max() <= 1
    for _, episode in frames.groupby("episode_index"):
        success = np.stack(episode[SUCCESS]).ravel()
        assert success[-1] and not success[:-1].any()  # each episode ends at its first success


def test_env_replays_the_recording_with_metaworld_success(recording):
    """The expert's recorded actions, replayed from the episode's seed, give the same states and succeed at the
    recorded last step, through the environment `lerobot-eval` makes."""
    config = MetaWorldStateEnvConfig(task=TASK, render_mode=None)
    assert config.episode_length == max_path_length(TASK) == 500 and config.fps == 80
    env = gym.make(METAWORLD_GYM_ID, **config.gym_kwargs)
    frames = _frames(recording.root)
    episode = frames[frames["episode_index"] == 1]
    observation, _ = env.reset(seed=recording.episode_seeds[1])
    for k, (state, action) in enumerate(zip(episode[OBS_STATE], episode[ACTION], strict=True)):
        np.testing.assert_allclose(observation["agent_pos"], state, rtol=0, atol=1e-6)
        observation, _, terminated, truncated, info = env.step(action)
        assert terminated == info["is_success"] == (k == len(episode) - 1) and not truncated
    env.close()


def test_env_episode_length_and_seeds():
    env = gym.make(METAWORLD_GYM_ID, **MetaWorldStateEnvConfig(task=TASK, render_mode=None).gym_kwargs)
    goals = [env.reset(seed=seed)[0]["agent_pos"][-3:] for seed in (100, 101, 100)]
    assert not np.allclose(goals[0], goals[1]) and np.array_equal(goals[0], goals[2])
    for step in range(1, 501):
        _, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))  # stays put: never succeeds
        assert not terminated and not info["is_success"] and truncated == (step == 500)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.unwrapped.step(np.zeros(3))
    env.close()
    with pytest.raises(ValueError, match=r"`episode_length` must be in \[1, 500\]"):
        MetaWorldStateEnvConfig(task=TASK, episode_length=501)


def test_env_observations_for_both_policies():
    config = MetaWorldStateEnvConfig(task=TASK, obs_type="environment_state_agent_pos")
    assert set(config.features) == {ACTION, "agent_pos", "environment_state"}
    env = MetaWorldStateEnv(TASK, obs_type="environment_state_agent_pos", render_mode=None)
    observation, _ = env.reset(seed=3)
    assert observation["agent_pos"].dtype == np.float32
    np.testing.assert_array_equal(observation["agent_pos"], observation["environment_state"])
    np.testing.assert_array_equal(env.render(), BLANK_FRAME)  # no render mode: no OpenGL needed
    env.close()


def test_env_renders_where_mujoco_can(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    env = MetaWorldStateEnv(TASK, render_size=64)
    env.reset(seed=0)
    try:
        image = env.render()
    except RuntimeError as error:
        pytest.skip(f"MuJoCo cannot render on this machine: {error}")
    finally:
        env.close()
    assert image.shape == (64, 64, 3) and image.dtype == np.uint8 and image.std() > 0


@pytest.mark.slow
def test_quick_benchmark_trains_srfmp_and_evaluates_it_at_one_step_and_the_configs(tmp_path, capsys):
    """The one record -> train -> eval run of MetaWorld: `--policies srfmp` on reach-v3, tiny budgets, records with
    `lerobot-rfmp-record-metaworld`, trains RFMP's config with `flow_type=srfmp` by `lerobot-train`, evaluates with
    `lerobot-eval` at one function evaluation and at the config's steps, times both, writes the page section;
    `--from-results` writes it again from `results.json`."""
    page = tmp_path / "metaworld.md"
    marker = f"<!-- {PAGE_SECTION}: begin (written by scripts/benchmark_metaworld.py --page) -->"
    page.write_text(f"# MetaWorld\n\n{marker}\nNot run yet.\n<!-- {PAGE_SECTION}: end -->\n\nHand-written.\n")
    output_dir = tmp_path / "bench"
    command = [sys.executable, BENCHMARK, "--output-dir", output_dir, "--tasks", TASK, "--policies", "srfmp"]
    output = run(*command, "--quick", "--page", page, timeout=1200)
    config_steps = json.loads(CONFIG.read_text())["policy"]["ode_steps"]
    assert "$ lerobot-rfmp-record-metaworld --task reach-v3" in output
    assert output.count("$ lerobot-train") == 1 and "--policy.flow_type=srfmp" in output
    assert output.count("$ lerobot-eval") == 2 and f"--policy.ode_steps={config_steps}" in output
    assert "--policy.ode_solver=euler --policy.ode_steps=1" in output

    run_dir = output_dir / "runs" / TASK / "srfmp"
    trained = json.loads((run_dir / "train" / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert trained["flow_type"] == "srfmp"
    results = json.loads((output_dir / "results.json").read_text())
    assert results["quick"] and results["environment"]["cpu"] and [r["task"] for r in results["results"]] == [TASK]
    runs = results["results"][0]["policies"]
    assert set(runs) == {"srfmp", "srfmp_nfe1"}
    assert runs["srfmp"]["sampling_settings"] == sampling_settings("rfmp")
    assert runs["srfmp_nfe1"]["sampling_settings"] == sampling_settings("rfmp") | {"ode_steps": 1}
    for folder, run_result in (("eval", runs["srfmp"]), ("eval_nfe1", runs["srfmp_nfe1"])):
        assert json.loads((run_dir / folder / "sampling_settings.json").read_text()) == run_result["sampling_settings"]
        assert run_result["method"] == "srfmp" and run_result["n_episodes"] == QUICK_BUDGET.eval_episodes
        assert run_result["train_steps"] == QUICK_BUDGET.steps and run_result["replan"]["median_ms"] > 0
    section = page.read_text()
    assert section.endswith("\n\nHand-written.\n") and "Not run yet." not in section
    assert (
        f"| {TASK} | SRFMP | euler, 1 step |" in section
        and f"| {TASK} | SRFMP | euler, {config_steps} steps |" in section
    )
    assert "Mean success: SRFMP (euler" in section and "--policies srfmp --quick --page" in section

    # A second call (in this process: nothing to start) finds the task finished and trains nothing; --from-results
    # only writes the page.
    capsys.readouterr()
    benchmark_main([str(part) for part in command[2:]] + ["--quick"])
    assert "$ lerobot-" not in capsys.readouterr().out
    page.write_text(f"{marker}\n<!-- {PAGE_SECTION}: end -->\n")
    benchmark_main(["--from-results", str(output_dir / "results.json"), "--page", str(page)])
    assert f"| {TASK} | SRFMP | euler, 1 step |" in page.read_text()
