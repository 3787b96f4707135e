"""LASA orientations on S^3 and poses on R^3 x S^3 x R: the construction, the metrics, the converter, the env."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGE, OBS_STATE

from lerobot_rfmp.datasets.convert_lasa import convert_lasa, dataset_features, main
from lerobot_rfmp.envs import LASA_GYM_ID, LasaEnv, LasaEnvConfig
from lerobot_rfmp.geometry.manifolds import factor_slices
from lerobot_rfmp.geometry.quaternions import (
    continuous_hemisphere,
    quaternion_distance,
    quaternion_exp,
    quaternion_log,
    quaternion_multiply,
)
from lerobot_rfmp.lasa import ALL_VARIANTS, AVAILABLE_SHAPES, POSE_SPEC, VARIANT_SPECS, load_demonstrations
from lerobot_rfmp.lasa.data import parse_task_description, task_description
from lerobot_rfmp.lasa.dataset_card import lasa_dataset_card_kwargs
from lerobot_rfmp.lasa.poses import ORIENTATION_RADIUS, Q_GOAL, planar_view
from lerobot_rfmp.metrics import (
    demonstration_bounds,
    dtw_distance,
    dtw_to_demonstration,
    fraction_on_manifold,
    normalized_coordinates,
    pointwise_distance,
    rollout_metrics,
)
from lerobot_rfmp.policy.feature_manifolds import feature_manifold, with_manifold

POSE_VARIANTS = ("orientation", "pose")


def quaternion_part(points: np.ndarray, variant: str) -> np.ndarray:
    return points[..., :4] if variant == "orientation" else points[..., 3:7]


# ---------------------------------------------------------------------------------------------------------------
# Quaternions.


def test_quaternion_product_exp_and_log():
    i, j, k = np.eye(4)[1:]
    np.testing.assert_array_equal(quaternion_multiply(i, j), k)
    np.testing.assert_array_equal(quaternion_multiply(j, i), -k)
    np.testing.assert_array_equal(quaternion_exp(np.zeros(3)), [1.0, 0.0, 0.0, 0.0])
    v = np.array([[0.3, -0.5, 0.2], [0.0, 0.0, 1.4]])
    np.testing.assert_allclose(quaternion_log(quaternion_exp(v)), v, atol=1e-15)
    np.testing.assert_allclose(quaternion_log(-quaternion_exp(v)), v, atol=1e-15)  # sign-invariant
    np.testing.assert_allclose(quaternion_distance(quaternion_exp(v), [1.0, 0, 0, 0]), [np.linalg.norm(v[0]), 1.4])


def test_quaternion_distance_is_sign_invariant_and_exact_at_zero():
    q = quaternion_exp(np.random.default_rng(0).normal(size=(50, 3)))
    assert np.all(quaternion_distance(q, q) == 0) and np.all(quaternion_distance(q, -q) == 0)
    p = quaternion_exp(np.random.default_rng(1).normal(size=(50, 3)))
    expected = np.arccos(np.clip(np.abs(np.sum(p * q, axis=-1)), 0, 1))
    np.testing.assert_allclose(quaternion_distance(p, q), expected, atol=1e-7)
    np.testing.assert_allclose(quaternion_distance(p, -q), expected, atol=1e-7)
    assert quaternion_distance(p, q).max() <= np.pi / 2


def test_continuous_hemisphere_flips_only_where_the_dot_product_is_negative():
    q = quaternion_exp(np.linspace(0, 1, 20)[:, None] * np.array([0.0, 0.0, 1.0]))
    signs = np.where(np.arange(20) % 3 == 0, -1.0, 1.0)[:, None]
    fixed = continuous_hemisphere(q * signs)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=-1) > 0)
    np.testing.assert_array_equal(fixed, -q)  # the first sample keeps its sign (-1)


# ---------------------------------------------------------------------------------------------------------------
# The construction.


@pytest.mark.parametrize("shape", ["Sshape", "GShape", "Multi_L"])
@pytest.mark.parametrize("variant", POSE_VARIANTS)
def test_unit_quaternions_continuous_hemisphere_shared_goal(shape, variant):
    demos = load_demonstrations(shape, variant)
    assert demos.positions.dtype == np.float64 and demos.dim == (4 if variant == "orientation" else 8)
    assert demos.positions.shape[:2] == (14 if shape == "Multi_L" else 7, 200)
    q = quaternion_part(demos.positions, variant)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, rtol=0, atol=1e-6)
    assert np.all(np.sum(q[:, 1:] * q[:, :-1], axis=-1) > 0)
    np.testing.assert_array_equal(demos.positions[:, -1], np.broadcast_to(demos.goal, demos.positions[:, -1].shape))
    np.testing.assert_array_equal(quaternion_part(demos.goal, variant), Q_GOAL)
    # The geodesic distance to the goal stays at most ORIENTATION_RADIUS (and reaches it), far from pi / 2.
    distances = quaternion_distance(q, Q_GOAL)
    assert distances.max() == pytest.approx(ORIENTATION_RADIUS)
    assert np.all(np.sum(q * Q_GOAL, axis=-1) > np.cos(ORIENTATION_RADIUS) - 1e-12)
    assert not demos.positions.flags.writeable and not demos.goal.flags.writeable


def test_pose_position_descends_and_gripper_closes_near_the_goal():
    demos = load_demonstrations("Sshape", "pose")
    planar = load_demonstrations("Sshape", "euclidean").positions
    position, gripper = demos.positions[..., :3], demos.positions[..., 7]
    np.testing.assert_array_equal(position[..., :2], planar)
    assert np.all(np.diff(position[..., 2], axis=1) <= 0) and np.all(position[:, -1] == 0)
    np.testing.assert_array_equal(demos.goal, [0, 0, 0, 0, 1, 0, 0, 0])
    assert np.all((gripper >= 0) & (gripper <= 1))
    assert np.all(gripper[:, :100] == 1) and np.all(gripper[:, -1] == 0)
    assert np.all(np.diff(gripper, axis=1) <= 0)  # it only closes
    closing = np.argmax(gripper < 1, axis=1)
    assert np.all(closing > 150)  # the last part of the path, here the last 25 % of the steps at most
    # The orientation variant is the pose's quaternion.
    np.testing.assert_array_equal(load_demonstrations("Sshape", "orientation").positions, demos.positions[..., 3:7])


def test_planar_view_recovers_the_shape():
    pose = load_demonstrations("Sshape", "pose").positions
    view = planar_view(load_demonstrations("Sshape", "orientation").positions, "orientation")
    scale = ORIENTATION_RADIUS / np.linalg.norm(pose[..., :3], axis=-1).max()
    np.testing.assert_allclose(view, scale * pose[..., :2], atol=1e-12)
    np.testing.assert_array_equal(planar_view(pose, "pose"), pose[..., :2])


def test_specs_tasks_and_unknown_names():
    assert VARIANT_SPECS == {"euclidean": "euclidean", "sphere": "sphere", "orientation": "sphere", "pose": POSE_SPEC}
    assert [name for name, _ in factor_slices(POSE_SPEC, 8)] == ["euclidean", "sphere", "euclidean"]
    assert load_demonstrations("Sshape", "pose").spec == POSE_SPEC
    tasks = {task_description("Sshape", variant) for variant in ALL_VARIANTS}
    assert len(tasks) == 4
    for variant in ALL_VARIANTS:
        assert parse_task_description(task_description("WShape", variant)) == ("WShape", variant)
    assert "Multi_L" in AVAILABLE_SHAPES
    with pytest.raises(ValueError, match="Unknown LASA variant 'quaternion'"):
        load_demonstrations("Sshape", "quaternion")


# ---------------------------------------------------------------------------------------------------------------
# Metrics.


@pytest.mark.parametrize("variant", POSE_VARIANTS)
def test_dtwd_of_a_demonstration_to_itself_is_zero_even_with_flipped_quaternions(variant):
    demos = load_demonstrations("Sshape", variant)
    assert dtw_to_demonstration(demos.positions[3], demos.positions, 3, variant) == 0.0
    assert dtw_to_demonstration(demos.positions[3], demos.positions, 2, variant) > 0.0
    flipped = demos.positions[3].copy()
    quaternion_part(flipped, variant)[::3] *= -1
    assert dtw_to_demonstration(flipped, demos.positions, 3, variant) == 0.0
    assert np.all(pointwise_distance(flipped, demos.positions[3], variant) == 0)
    # The jerk is measured on the continuous hemisphere: the flips add none.
    dt = 1.0 / demos.fps
    assert rollout_metrics(flipped, flipped[1:], demos.positions, 3, variant, dt) == rollout_metrics(
        demos.positions[3], demos.positions[3, 1:], demos.positions, 3, variant, dt
    )


def test_pose_distance_is_the_root_of_the_sum_of_squares_of_the_factors():
    a = np.array([1.0, 2.0, 3.0, *quaternion_exp(np.array([0.2, 0.0, 0.0])), 0.5])
    b = np.array([1.0, 5.0, 7.0, *(-quaternion_exp(np.array([0.0, 0.1, 0.0]))), 0.0])
    angle = quaternion_distance(a[3:7], b[3:7])
    assert angle == pytest.approx(np.arccos(np.cos(0.2) * np.cos(0.1)))
    assert pointwise_distance(a, b, "pose") == pytest.approx(np.sqrt(25.0 + angle**2 + 0.25))
    assert pointwise_distance(a[3:7], b[3:7], "orientation") == pytest.approx(angle)


def test_product_dtw_matches_dtaidistance_where_the_distances_agree():
    # With every quaternion equal, the pose distance is the Euclidean one of the other factors.
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(30, 8)), rng.normal(size=(23, 8))
    a[:, 3:7] = b[:, 3:7] = Q_GOAL
    assert dtw_distance(a, b, "pose") == pytest.approx(dtw_distance(np.delete(a, range(3, 7), 1), b[:, [0, 1, 2, 7]]))


def test_pose_normalization_and_fraction_on_manifold():
    demos = load_demonstrations("Sshape", "pose")
    low, high = demonstration_bounds(demos.positions)
    normalized = normalized_coordinates(demos.positions, "pose", low, high)
    np.testing.assert_array_equal(normalized[..., 3:7], demos.positions[..., 3:7])
    assert normalized[..., [0, 1, 2, 7]].min() == -1 and normalized[..., [0, 1, 2, 7]].max() == 1
    actions = np.tile(demos.goal, (4, 1))
    actions[1, 0] = 1e6  # a position far away is still on R^3
    actions[2, 3:7] *= 1.01  # off S^3
    actions[3, 7] = np.nan
    assert fraction_on_manifold(actions, "pose") == 0.5
    assert fraction_on_manifold(actions[:, 3:7], "orientation") == 0.75
    with pytest.raises(ValueError, match="variant"):
        fraction_on_manifold(actions, "quaternion")


# ---------------------------------------------------------------------------------------------------------------
# The converter and the feature manifolds.


@pytest.fixture(scope="module", params=POSE_VARIANTS)
def converted_pose_sshape(request, tmp_path_factory):
    """(variant, root) of the Sshape converted on "orientation" and "pose", with an environment state."""
    root = tmp_path_factory.mktemp("lasa_poses") / f"sshape_{request.param}"
    return request.param, convert_lasa("Sshape", request.param, root, environment_state=True)


def test_converted_pose_dataset_round_trip(converted_pose_sshape):
    variant, root = converted_pose_sshape
    dataset = LeRobotDataset(f"local/lasa_sshape_{variant}", root=root)
    demos = load_demonstrations("Sshape", variant)
    assert dataset.num_episodes == 7 and dataset.num_frames == 7 * 200 and dataset.fps == demos.fps
    assert OBS_IMAGE not in dataset.features
    names = ["qw", "qx", "qy", "qz"] if variant == "orientation" else ["x", "y", "z", "qw", "qx", "qy", "qz", "gripper"]
    for key in (OBS_STATE, ACTION, OBS_ENV_STATE):
        assert dataset.meta.features[key]["names"] == names
        assert feature_manifold(dataset.meta, key) == VARIANT_SPECS[variant]
    assert feature_manifold(LeRobotDatasetMetadata(f"local/lasa_sshape_{variant}", root=root), ACTION) == (
        "sphere" if variant == "orientation" else "euclidean:3,sphere:4,euclidean:1"
    )
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["features"][ACTION]["info"] == {"manifold": VARIANT_SPECS[variant], "commands": OBS_STATE}
    columns = dataset.hf_dataset.with_format("numpy")
    states = np.stack(columns[OBS_STATE]).reshape(7, 200, demos.dim)
    actions = np.stack(columns[ACTION]).reshape(7, 200, demos.dim)
    np.testing.assert_array_equal(states, demos.positions.astype(np.float32))
    np.testing.assert_array_equal(actions[:, :-1], states[:, 1:])
    q = quaternion_part(states.astype(np.float64), variant)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)
    assert np.all(np.sum(q[:, 1:] * q[:, :-1], axis=-1) > 0)
    assert parse_task_description(dataset[0]["task"]) == ("Sshape", variant)


def test_pose_datasets_refuse_images(tmp_path, capsys):
    with pytest.raises(ValueError, match="state-only"):
        convert_lasa("Sshape", "pose", tmp_path / "out", images=True)
    with pytest.raises(ValueError, match="state-only"):
        dataset_features("orientation", images=True)
    assert not (tmp_path / "out").exists()
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "orientation" in capsys.readouterr().out


def test_every_variant_declares_its_manifold():
    for variant in ALL_VARIANTS:
        features = dataset_features(variant, environment_state=True)
        assert (OBS_IMAGE in features) == (variant in ("euclidean", "sphere"))
        for key in (OBS_STATE, ACTION, OBS_ENV_STATE):
            assert feature_manifold(features, key) == VARIANT_SPECS[variant]
        assert feature_manifold(features, OBS_IMAGE) is None and feature_manifold(features, "missing") is None


def test_feature_manifold_of_a_users_own_feature():
    feature = {"dtype": "float32", "shape": (7,), "names": None, "info": {"video.codec": "kept"}}
    declared = with_manifold(feature, "euclidean:3,sphere:4")
    assert declared["info"] == {"video.codec": "kept", "manifold": "euclidean:3,sphere:4"}
    assert "manifold" not in feature["info"]
    assert feature_manifold({"action": declared}, "action") == "euclidean:3,sphere:4"
    with pytest.raises(ValueError, match="total size"):
        with_manifold(feature, "euclidean:3,sphere:3")
    with pytest.raises(ValueError, match="declares an invalid manifold"):
        feature_manifold({"action": {**feature, "info": {"manifold": "torus"}}}, "action")
    with pytest.raises(TypeError, match="spec string"):
        feature_manifold({"action": {**feature, "info": {"manifold": ["sphere"]}}}, "action")


def test_dataset_card_of_a_pose_dataset():
    text = lasa_dataset_card_kwargs("Sshape", "pose", 43, images=False)["dataset_description"]
    assert POSE_SPEC in text and "(qw, qx" not in text and "--no-images" not in text and "state-only" in text
    text = lasa_dataset_card_kwargs("Sshape", "orientation", 43, images=False)["dataset_description"]
    assert "unit quaternions (qw, qx, qy, qz)" in text


# ---------------------------------------------------------------------------------------------------------------
# The environment.


def replay(env: LasaEnv, demo: np.ndarray, n_steps: int) -> list:
    return [env.step(demo[min(k + 1, len(demo) - 1)].astype(np.float32)) for k in range(n_steps)]


@pytest.mark.filterwarnings("ignore:.*Box .* space")  # the pose's position is unbounded on purpose
@pytest.mark.parametrize("variant", POSE_VARIANTS)
def test_pose_env_passes_the_gymnasium_checks_and_renders(variant):
    env = gym.make(LASA_GYM_ID, variant=variant, obs_type="environment_state_agent_pos", start="random")
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    assert env.render().shape == (384, 384, 3)


@pytest.mark.parametrize("variant", POSE_VARIANTS)
def test_pose_env_replays_a_demonstration_to_success(variant):
    demos = load_demonstrations("Sshape", variant)
    env = LasaEnv(variant=variant, episode_length=220)
    observation, info = env.reset(seed=1)
    assert info["demo_index"] == 1
    np.testing.assert_array_equal(observation["agent_pos"], demos.positions[1, 0].astype(np.float32))
    assert env.observation_space["agent_pos"].shape == env.action_space.shape == (demos.dim,)
    results = replay(env, demos.positions[1], 220)
    assert [r[-1]["is_success"] for r in results] == [False] * 219 + [True]
    assert results[-1][-1]["dtw_distance"] < 1e-5 and min(r[1] for r in results) > -1e-5
    # Flipping the sign of the quaternion changes neither the reward nor the success.
    env.reset(seed=1)
    flipped = demos.positions[1].copy()
    quaternion_part(flipped, variant)[1::2] *= -1
    flipped_results = replay(env, flipped, 220)
    assert flipped_results[-1][-1]["is_success"]
    np.testing.assert_allclose([r[1] for r in flipped_results], [r[1] for r in results], atol=1e-6)
    # Stopping short of the goal is no success.
    env.reset(seed=1)
    assert not replay(env, demos.positions[1, :170], 220)[-1][-1]["is_success"]


def test_pose_success_needs_every_factor_at_the_goal():
    env = LasaEnv(variant="pose", episode_length=1)
    goal = env.demos.goal
    for offset, success in [
        ((), True),
        ((0, 5.0), False),  # 5 mm away
        ((7, 0.5), False),  # gripper half open
        ((7, 0.01), True),
    ]:
        env.reset(seed=0)
        action = goal.copy()
        if offset:
            action[offset[0]] += offset[1]
        assert env.step(action)[-1]["is_success"] == success
    env.reset(seed=0)
    tilted = quaternion_multiply(goal[3:7], quaternion_exp(np.array([0.0, 0.0, 0.2])))  # 0.2 rad away on S^3
    assert not env.step(np.concatenate([goal[:3], tilted, [0.0]]))[-1]["is_success"]
    env.reset(seed=0)
    assert env.step(np.concatenate([goal[:3], -goal[3:7], [0.0]]))[-1]["is_success"]  # -q is the same


def test_pose_actions_are_projected_onto_the_manifold():
    env = LasaEnv(variant="pose")
    env.reset(seed=0)
    observation, reward, *_ = env.step(np.array([1e30, -2.0, 3.0, 0.0, 30.0, 0.0, -40.0, 1.7]))
    state = observation["agent_pos"]
    assert state.dtype == np.float32 and np.isfinite(state).all() and np.isfinite(reward)
    np.testing.assert_allclose(state[3:], [0.0, 0.6, 0.0, -0.8, 1.0], atol=1e-7)
    assert env.step(np.array([0, 0, 0, 1e-300, 0, 0, 0, -3.0]))[0]["agent_pos"][3:].tolist() == [1, 0, 0, 0, 0]
    orientation = LasaEnv(variant="orientation")
    orientation.reset(seed=0)
    state = orientation.step(np.array([2.0, 0.0, 0.0, 0.0]))[0]["agent_pos"]
    np.testing.assert_array_equal(state, [1.0, 0.0, 0.0, 0.0])
    for seed in range(5):  # random starts stay on the manifold too
        start = LasaEnv(variant="pose", start="random").reset(seed=seed)[0]["agent_pos"]
        assert abs(np.linalg.norm(start[3:7]) - 1) < 1e-6 and 0 <= start[7] <= 1


@pytest.mark.parametrize(
    ("variant", "action", "message"),
    [
        ("pose", [0.0] * 7, "shape"),
        ("pose", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "quaternion of An action must be a nonzero"),
        ("pose", [0.0, 0.0, np.nan, 1.0, 0.0, 0.0, 0.0, 1.0], "finite"),
        ("pose", [1e39, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "float32 range"),
        ("orientation", [0.0, 0.0, 0.0, 0.0], "nonzero"),
        ("orientation", [1.0, 0.0, 0.0], "shape"),
    ],
)
def test_pose_env_refuses_bad_actions(variant, action, message):
    env = LasaEnv(variant=variant)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(np.array(action))


@pytest.mark.parametrize("variant", POSE_VARIANTS)
def test_pose_env_and_config_refuse_pixels(variant):
    for obs_type in ("pixels", "pixels_agent_pos"):
        with pytest.raises(ValueError, match="state-only"):
            LasaEnv(variant=variant, obs_type=obs_type)
        with pytest.raises(ValueError, match="state-only"):
            LasaEnvConfig(variant=variant, obs_type=obs_type)
    config = LasaEnvConfig(variant=variant, obs_type="environment_state_agent_pos")
    dim = load_demonstrations("Sshape", variant).dim
    assert {key: feature.shape for key, feature in config.features.items()} == {
        "action": (dim,),
        "agent_pos": (dim,),
        "environment_state": (dim,),
    }


def test_pose_env_through_lerobot():
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import preprocess_observation

    vector_env = make_env(LasaEnvConfig(variant="pose", episode_length=5), n_envs=2)["lasa"][0]
    try:
        observation, _ = vector_env.reset(seed=[0, 1])
        assert preprocess_observation(observation)["observation.state"].shape == (2, 8)
        for _ in range(5):
            _, _, _, truncated, info = vector_env.step(observation["agent_pos"])
        assert truncated.all() and info["final_info"]["dtw_distance"].shape == (2,)
        assert vector_env.call("task_description")[0] == task_description("Sshape", "pose")
    finally:
        vector_env.close()
