"""The LASA gymnasium environment and its LeRobot configuration."""

import re
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lerobot_rfmp.envs import LASA_GYM_ID, LasaEnv, LasaEnvConfig
from lerobot_rfmp.lasa import VARIANTS, load_demonstrations, render_observation_image
from lerobot_rfmp.lasa.rendering import render_camera


def replay(env: LasaEnv, demo: np.ndarray, n_steps: int):
    """Step `env` with the demonstration's next positions (the last one repeated), as the dataset's actions are."""
    results = []
    for k in range(n_steps):
        results.append(env.step(demo[min(k + 1, len(demo) - 1)].astype(np.float32)))
    return results


@pytest.mark.filterwarnings("ignore:.*Box .* space")  # the planar spaces are unbounded on purpose
@pytest.mark.parametrize("obs_type", ["state", "pixels_agent_pos"])
@pytest.mark.parametrize("variant", VARIANTS)
def test_check_env(variant, obs_type):
    env = gym.make(LASA_GYM_ID, variant=variant, obs_type=obs_type, start="random")
    check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.parametrize("variant", VARIANTS)
def test_spaces_and_observations(variant):
    env = LasaEnv(variant=variant, obs_type="pixels_agent_pos")
    dim = 2 if variant == "euclidean" else 3
    assert env.action_space.shape == (dim,) and env.action_space.dtype == np.float32
    assert env.observation_space["agent_pos"].dtype == np.float32
    observation, _ = env.reset(seed=0)
    assert observation["agent_pos"].shape == (dim,) and observation["agent_pos"].dtype == np.float32
    assert observation["pixels"].shape == (48, 48, 3) and observation["pixels"].dtype == np.uint8
    assert env.task == "Sshape"
    assert env.task_description == load_demonstrations("Sshape", variant).task
    assert env.metadata["render_fps"] == load_demonstrations("Sshape", variant).fps


@pytest.mark.parametrize("start", ["demo", "random"])
def test_same_seed_same_rollout(start):
    def rollout():
        env = LasaEnv(variant="sphere", start=start)
        observation, _ = env.reset(seed=11)
        path = [observation["agent_pos"]]
        for k in range(5):
            path.append(env.step(np.array([0.01 * k, 0.0, 1.0], dtype=np.float32))[0]["agent_pos"])
        return np.stack(path)

    np.testing.assert_array_equal(rollout(), rollout())


def test_random_starts_are_near_the_demonstration_starts():
    env = LasaEnv(start="random", start_noise=0.05)
    starts = load_demonstrations("Sshape", "euclidean").positions[:, 0]
    samples = np.stack([env.reset(seed=seed)[0]["agent_pos"] for seed in range(20)])
    distances = np.linalg.norm(samples[:, None] - starts[None], axis=-1).min(axis=1)
    assert 0 < distances.max() < 15  # mm; the noise is 5% of the 64 mm extent per axis
    sphere = LasaEnv(variant="sphere", start="random")
    np.testing.assert_allclose(np.linalg.norm(sphere.reset(seed=0)[0]["agent_pos"]), 1.0, atol=1e-6)


def test_demo_starts_follow_the_seed_then_cycle():
    env = LasaEnv()
    starts = load_demonstrations("Sshape", "euclidean").positions[:, 0].astype(np.float32)
    assert env.reset(seed=9)[1]["demo_index"] == 2
    indices = [env.reset()[1]["demo_index"] for _ in range(7)]
    assert indices == [3, 4, 5, 6, 0, 1, 2]
    observation, _ = env.reset(seed=4)
    np.testing.assert_array_equal(observation["agent_pos"], starts[4])


@pytest.mark.parametrize("variant", VARIANTS)
def test_success_only_at_the_last_step_and_at_the_goal(variant):
    env = gym.make(LASA_GYM_ID, variant=variant)
    demo = load_demonstrations("Sshape", variant).positions[0]
    env.reset(seed=0)
    results = replay(env, demo, 250)
    assert [info["is_success"] for *_, info in results] == [False] * 249 + [True]
    assert [truncated for *_, truncated, _ in results] == [False] * 249 + [True]
    assert not any(terminated for _, _, terminated, _, _ in results)
    assert "dtw_distance" not in results[0][-1]
    assert results[-1][-1]["dtw_distance"] < 1e-5  # replaying a demonstration
    assert max(reward for _, reward, *_ in results) <= 0 and min(reward for _, reward, *_ in results) > -1e-5

    # Reaching the goal at step 200 and then leaving it is no success.
    env.reset(seed=0)
    away = demo[100].astype(np.float32)
    results = replay(env, demo, 200) + [env.step(away) for _ in range(50)]
    assert not any(info["is_success"] for *_, info in results)
    assert results[-1][-1]["dtw_distance"] > 0.1


def test_episode_length():
    env = gym.make(LASA_GYM_ID, episode_length=30, max_episode_steps=30)
    demo = load_demonstrations("Sshape", "euclidean").positions[0]
    env.reset(seed=0)
    results = replay(env, demo, 30)
    assert results[-1][3] and not any(truncated for *_, truncated, _ in results[:-1])
    assert not results[-1][-1]["is_success"]  # far from the goal after 30 steps


def test_step_before_reset_and_after_the_episode_end_is_refused():
    env = LasaEnv(episode_length=3)
    action = np.zeros(2, dtype=np.float32)
    with pytest.raises(gym.error.ResetNeeded, match=r"Call `reset\(\)` before `step\(\)`"):
        env.step(action)
    env.reset(seed=0)
    *_, truncated, info = [env.step(action) for _ in range(3)][-1]
    assert truncated and "dtw_distance" in info
    with pytest.raises(gym.error.ResetNeeded, match="ended .* after its `episode_length` of 3 steps"):
        env.step(action)
    env.reset(seed=0)
    assert not env.step(action)[3]


@pytest.mark.parametrize(
    ("variant", "start_noise"), [("euclidean", 1e37), ("sphere", 1e308), ("pose", 1e37), ("euclidean", 1e300)]
)
def test_a_start_noise_whose_starts_overflow_is_refused(variant, start_noise):
    with pytest.raises(ValueError, match=re.escape(f"`start_noise` {start_noise} times the demonstrations' extent")):
        LasaEnv(variant=variant, start="random", start_noise=start_noise)


def test_huge_start_noise_on_the_sphere_gives_starts_on_the_sphere():
    env = LasaEnv(variant="sphere", start="random", start_noise=1e160)
    for seed in range(5):
        observation, _ = env.reset(seed=seed)
        assert abs(np.linalg.norm(observation["agent_pos"]) - 1) < 1e-6


def test_lerobot_eval_without_episodes_is_refused_naming_the_flag(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["/venv/bin/lerobot-eval", "--env.type=lasa", "--eval.n_episodes=0"])
    with pytest.raises(ValueError, match="`--eval.n_episodes` is 0: LeRobot would evaluate no episode"):
        LasaEnvConfig()
    monkeypatch.setattr(sys, "argv", ["/venv/bin/lerobot-eval", "--env.type=lasa", "--eval.n_episodes=1"])
    LasaEnvConfig()


def test_sphere_actions_are_projected():
    env = LasaEnv(variant="sphere")
    env.reset(seed=0)
    observation, *_ = env.step(np.array([0.0, 3.0, 4.0], dtype=np.float32))
    np.testing.assert_allclose(observation["agent_pos"], [0.0, 0.6, 0.8], atol=1e-7)


@pytest.mark.parametrize(
    ("variant", "action", "message"),
    [
        ("euclidean", [np.nan, 0.0], "finite"),
        ("euclidean", [np.inf, 0.0], "finite"),
        ("euclidean", [0.0, 0.0, 1.0], "shape"),
        ("sphere", [0.0, 1.0], "shape"),
        ("sphere", [0.0, 0.0, 0.0], "nonzero"),
    ],
)
def test_invalid_actions(variant, action, message):
    env = LasaEnv(variant=variant)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(np.array(action, dtype=np.float32))


def test_actions_beyond_float32_are_refused_on_the_plane():
    env = LasaEnv(variant="euclidean")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="float32 range"):
        env.step(np.array([1e39, 0.0]))
    observation, reward, *_ = env.step(np.array([3e38, -3e38]))  # representable: kept, finite
    assert np.isfinite(observation["agent_pos"]).all() and np.isfinite(reward)


@pytest.mark.parametrize("scale", [1e200, 1e-300])
def test_huge_and_tiny_actions_land_on_the_sphere(scale):
    env = LasaEnv(variant="sphere")
    env.reset(seed=0)
    observation, *_ = env.step(np.array([0.0, 0.6, 0.8]) * scale)
    np.testing.assert_allclose(observation["agent_pos"], [0.0, 0.6, 0.8], atol=1e-7)


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ({"start_noise": float("nan")}, "`start_noise` must be a finite number"),
        ({"start_noise": -0.1}, "`start_noise` must be >= 0"),
        ({"goal_tolerance": -0.01}, "`goal_tolerance` must be > 0"),
        ({"goal_tolerance": float("inf")}, "`goal_tolerance` must be a finite number"),
        ({"episode_length": 0}, "`episode_length` must be >= 1"),
    ],
)
def test_bad_numeric_settings_are_named(setting, message):
    with pytest.raises(ValueError, match=message):
        LasaEnv(**setting)
    with pytest.raises(ValueError, match=message):
        LasaEnvConfig(**setting)


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ({"goal_tolerance": None}, "`goal_tolerance` must be a real number. Got None."),
        ({"episode_length": "100"}, "`episode_length` must be an integer. Got '100'."),
        ({"episode_length": 100.0}, "`episode_length` must be an integer. Got 100.0."),
        ({"start_noise": True}, "`start_noise` must be a real number. Got True."),
    ],
)
def test_settings_of_the_wrong_type_are_named_at_construction(setting, message):
    with pytest.raises(TypeError, match=message):
        LasaEnv(**setting)
    with pytest.raises(TypeError, match=message):
        LasaEnvConfig(**setting)


@pytest.mark.parametrize("variant", VARIANTS)
def test_pixels_match_the_dataset_pictures(variant):
    env = LasaEnv(variant=variant, obs_type="pixels")
    positions = load_demonstrations("Sshape", variant).positions
    states = positions[5].astype(np.float32)  # the dataset's observation.state
    observation, _ = env.reset(seed=5)
    pictures = [observation["pixels"]] + [result[0]["pixels"] for result in replay(env, positions[5], 199)]
    for k in (0, 1, 60, 199):
        np.testing.assert_array_equal(pictures[k], render_observation_image(states[: k + 1], variant, positions))


@pytest.mark.parametrize("variant", VARIANTS)
def test_render(variant):
    env = gym.make(LASA_GYM_ID, variant=variant)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.shape == (384, 384, 3) and frame.dtype == np.uint8


def test_invalid_arguments():
    with pytest.raises(ValueError, match="obs_type"):
        LasaEnv(obs_type="rgb")
    with pytest.raises(ValueError, match="start"):
        LasaEnv(start="middle")
    with pytest.raises(ValueError, match="Unknown LASA shape"):
        LasaEnv(shape="Circle")


def test_config_features():
    config = LasaEnvConfig(task="WShape", variant="sphere", obs_type="pixels_agent_pos")
    assert config.type == "lasa"
    assert config.gym_id == LASA_GYM_ID
    assert config.fps == load_demonstrations("WShape", "sphere").fps
    assert {key: feature.shape for key, feature in config.features.items()} == {
        "action": (3,),
        "agent_pos": (3,),
        "pixels": (48, 48, 3),
    }
    assert config.features_map["pixels"] == "observation.image"
    assert LasaEnvConfig().features.keys() == {"action", "agent_pos"}
    with pytest.raises(ValueError, match="fps"):
        LasaEnvConfig(fps=10)
    with pytest.raises(ValueError, match="obs_type"):
        LasaEnvConfig(obs_type="environment_state")


def test_make_env_through_lerobot():
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import preprocess_observation

    config = LasaEnvConfig(variant="sphere", obs_type="pixels_agent_pos", episode_length=20)
    vector_env = make_env(config, n_envs=2)["lasa"][0]
    try:
        observation, _ = vector_env.reset(seed=[0, 1])
        batch = preprocess_observation(observation)
        assert batch["observation.state"].shape == (2, 3)
        assert batch["observation.image"].shape == (2, 3, 48, 48)
        assert vector_env.call("_max_episode_steps") == (20, 20)
        assert vector_env.call("task_description")[0] == "Draw the LASA Sshape on the sphere"
        for _ in range(20):
            _, _, _, truncated, info = vector_env.step(observation["agent_pos"])
        assert truncated.all()
        assert info["final_info"]["dtw_distance"].shape == (2,)
    finally:
        vector_env.close()


def test_environment_state_is_a_copy_of_the_position():
    env = LasaEnv(obs_type="environment_state_agent_pos")
    observation, _ = env.reset(seed=0)
    np.testing.assert_array_equal(observation["environment_state"], observation["agent_pos"])
    config = LasaEnvConfig(obs_type="environment_state_agent_pos")
    assert config.features["environment_state"].shape == (2,)
    assert config.features_map["environment_state"] == "observation.environment_state"


@pytest.mark.parametrize("variant", VARIANTS)
def test_cameras_match_the_dataset_pictures(variant):
    env = LasaEnv(variant=variant, obs_type="pixels_agent_pos", cameras=("full", "wrist"), image_size=32)
    check_env(env.unwrapped, skip_render_check=True)
    positions = load_demonstrations("Sshape", variant).positions
    states = positions[2].astype(np.float32)
    observation, _ = env.reset(seed=2)
    assert set(observation["pixels"]) == {"full", "wrist"} and observation["pixels"]["full"].shape == (32, 32, 3)
    pictures = [observation["pixels"]] + [result[0]["pixels"] for result in replay(env, positions[2], 60)]
    for k in (0, 60):
        for camera in ("full", "wrist"):
            expected = render_camera(states[: k + 1], variant, positions, camera, 32)
            np.testing.assert_array_equal(pictures[k][camera], expected)


def test_cameras_through_lerobots_env_config():
    config = LasaEnvConfig(variant="sphere", obs_type="pixels", cameras=["full", "wrist"], image_size=64)
    assert config.features["pixels/wrist"].shape == (64, 64, 3)
    assert config.features_map["pixels/full"] == "observation.images.full"
    with pytest.raises(ValueError, match="`cameras` are seen with `obs_type` pixels or pixels_agent_pos"):
        LasaEnvConfig(obs_type="state", cameras=["full"])
    with pytest.raises(ValueError, match="distinct cameras among"):
        LasaEnv(obs_type="pixels", cameras=("side",))
