"""RFMP on products with sphere factors (poses [x, y, z, qw, qx, qy, qz, gripper] on R^3 x S^3 x R) and on S^3.

The geometry factor by factor in float64, the per-factor normalization, the quaternion sign check, the manifold
from the dataset's metadata, the policy (EMA, checkpoints, every solver, sampling temperature) and one real
`lerobot-train` and `lerobot-eval` run on poses.
"""

import json
import logging

import numpy as np
import pytest
import torch
from helpers.commands import BIN, run
from lerobot.configs import NormalizationMode
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_rfmp.geometry.action_space import ActionSpace
from lerobot_rfmp.geometry.manifolds import make_manifold
from lerobot_rfmp.geometry.ode_solvers import FIXED_STEP_SOLVERS, ODE_SOLVERS
from lerobot_rfmp.geometry.quaternions import continuous_hemisphere
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.feature_manifolds import with_manifold
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy
from lerobot_rfmp.policy.processor_rfmp import (
    FactorNormalizerProcessorStep,
    FactorUnnormalizerProcessorStep,
    make_rfmp_pre_post_processors,
)

POSE = "euclidean:3,sphere:4,euclidean:1"
SPACES = [(POSE, 8), ("sphere", 4)]  # a pose, and a unit quaternion alone
SEEDS = [0, 1, 2]


def points(spec: str, dim: int, *shape: int, seed: int = 0, dtype=torch.float64) -> torch.Tensor:
    """Points spread over the manifold: the wrapped Gaussian of sigma 1 on sphere factors."""
    generator = torch.Generator().manual_seed(seed)
    base = ActionSpace(spec, dim, euclidean_sigma=2.0, sphere_sigma=1.0).base_distribution
    return base.sample(shape, generator=generator, dtype=dtype)


def config_on(spec: str | None = POSE, dim: int = 8, **kwargs) -> RFMPConfig:
    return RFMPConfig(
        manifold=spec,
        device="cpu",
        input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (dim,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (dim,))},
        **{"references_per_sample": 4, "context_window": 8, "references_past_end": 2, **kwargs},
    )


def dataset_features(action_spec: str | None, state_spec: str | None = None, dim: int = 8) -> dict:
    """The `features` of a dataset's metadata whose action and state declare these manifolds (None: none)."""
    vector = {"dtype": "float32", "shape": (dim,), "names": None}
    return {
        key: with_manifold(vector, spec) if spec is not None else vector
        for key, spec in ((ACTION, action_spec), (OBS_STATE, state_spec))
    }


def smooth_windows(config: RFMPConfig, batch_size: int = 4) -> dict[str, torch.Tensor]:
    """A training batch whose windows move smoothly on the manifold (continuous quaternion hemispheres)."""
    spec, dim = config.manifold, config.action_feature.shape[0]
    lengths = {OBS_STATE: len(config.observation_delta_indices), ACTION: len(config.action_delta_indices)}
    batch = {"episode_index": torch.tensor([3, 5, 7, 9][:batch_size])}
    space = ActionSpace(spec, dim)
    for key, length in lengths.items():
        start = points(spec, dim, batch_size, 1, seed=len(key), dtype=torch.float32)
        step = space.manifold.proju(start, 0.02 * torch.randn(batch_size, 1, dim))
        batch[key] = space.manifold.expmap(start, torch.arange(length).view(1, -1, 1) * step)
        batch[f"{key}_is_pad"] = torch.zeros(batch_size, length, dtype=torch.bool)
    return batch


def random_stats(dim: int) -> dict[str, dict[str, np.ndarray]]:
    generator = np.random.default_rng(0)
    low = generator.uniform(-300, -1, dim).astype(np.float32)
    spread = generator.uniform(1, 300, dim).astype(np.float32)
    return {
        key: {"min": low, "max": low + spread, "mean": low + spread / 3, "std": spread / 4}
        for key in (OBS_STATE, ACTION)
    }


# Geometry, factor by factor, in float64.


@pytest.mark.parametrize("seed", SEEDS)
def test_product_maps_are_each_factor_s_own_and_inverse_to_each_other(seed):
    space = ActionSpace(POSE, 8)
    x, y = points(POSE, 8, 64, seed=seed), points(POSE, 8, 64, seed=seed + 100)
    u = space.manifold.logmap(x, y)
    torch.testing.assert_close(space.manifold.expmap(x, u), y)
    squared_distance = torch.zeros(64, dtype=torch.float64)
    for name, part in space.factors:
        factor = make_manifold(name, part.stop - part.start)
        torch.testing.assert_close(u[:, part], factor.logmap(x[:, part], y[:, part]))
        torch.testing.assert_close(factor.expmap(x[:, part], u[:, part]), y[:, part])
        v = factor.proju(x[:, part], torch.randn(64, part.stop - part.start, dtype=torch.float64))
        torch.testing.assert_close(factor.logmap(x[:, part], factor.expmap(x[:, part], 0.5 * v)), 0.5 * v)
        squared_distance += factor.dist(x[:, part], y[:, part]) ** 2
    torch.testing.assert_close(space.manifold.dist(x, y), squared_distance.sqrt())


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("spec,dim", SPACES)
def test_geodesic_path_runs_at_constant_speed_from_the_base_sample_to_the_data(spec, dim, seed):
    space = ActionSpace(spec, dim)
    x0 = space.base_distribution.sample((32,), generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    x1 = points(spec, dim, 32, seed=seed + 100)
    torch.testing.assert_close(space.path.compute_xt(x0, x1, torch.zeros(32, dtype=torch.float64)), x0)
    torch.testing.assert_close(space.path.compute_xt(x0, x1, torch.ones(32, dtype=torch.float64)), x1)
    for t in (0.1, 0.4, 0.5, 0.9):
        times = torch.full((32,), t, dtype=torch.float64)
        xt, ut = space.path.sample_location_and_conditional_flow(x0, x1, times)
        assert space.check_point(xt, atol=1e-12) == (True, None)
        for name, part in space.factors:
            factor = make_manifold(name, part.stop - part.start)
            length = factor.dist(x0[:, part], x1[:, part])
            torch.testing.assert_close(factor.dist(x0[:, part], xt[:, part]), t * length)  # arc length t L
            torch.testing.assert_close(ut[:, part].norm(dim=-1), length)  # speed L at every t


@pytest.mark.parametrize("spec,dim", SPACES)
def test_base_samples_lie_on_the_manifold_at_every_temperature(spec, dim):
    space = ActionSpace(spec, dim)
    for seed in SEEDS:
        for temperature in (0.0, 0.25, 1.0, 3.0):
            x = space.base_distribution.sample(
                (500,), temperature=temperature, generator=torch.Generator().manual_seed(seed), dtype=torch.float64
            )
            assert space.check_point(x, atol=1e-12) == (True, None)
    mean = torch.zeros(dim, dtype=torch.float64)
    mean[6 if spec == POSE else 3] = 1  # the pole of S^3, zero on the Euclidean factors
    torch.testing.assert_close(
        space.base_distribution.sample((3,), temperature=0.0, dtype=torch.float64), mean.expand(3, -1)
    )


def test_the_action_space_allows_dopri5_on_euclidean_spaces_only():
    assert ActionSpace("euclidean", 3).solvers == ODE_SOLVERS
    for spec, dim in SPACES:
        space = ActionSpace(spec, dim)
        assert space.solvers == FIXED_STEP_SOLVERS
        for method in FIXED_STEP_SOLVERS:
            space.check_solver(method)
        with pytest.raises(ValueError, match=f"'dopri5' solver only integrates on Euclidean.*'{spec}'"):
            space.check_solver("dopri5")
    assert ActionSpace(POSE, 8).quaternion_slices == (slice(3, 7),)
    assert ActionSpace("sphere", 4).quaternion_slices == (slice(0, 4),)
    assert ActionSpace("sphere", 3).quaternion_slices == ()


# Per-factor normalization.


@pytest.mark.parametrize("mode", [NormalizationMode.MIN_MAX, NormalizationMode.MEAN_STD])
def test_per_factor_normalization_round_trip_leaves_the_quaternion_untouched(mode, tmp_path):
    mapping = {"VISUAL": NormalizationMode.IDENTITY, "STATE": mode, "ACTION": mode}
    config = config_on(normalization_mapping=mapping)
    assert config.factor_normalization_mapping == {"STATE": mode, "ACTION": mode}
    assert config.normalization_mapping["ACTION"] == NormalizationMode.IDENTITY  # LeRobot's step leaves it whole
    stats = random_stats(8)
    preprocessor, postprocessor = make_rfmp_pre_post_processors(config, stats)
    assert isinstance(preprocessor.steps[-1], FactorNormalizerProcessorStep)
    assert isinstance(postprocessor.steps[0], FactorUnnormalizerProcessorStep)
    x = points(POSE, 8, 64, dtype=torch.float32) * torch.tensor([100.0] * 3 + [1.0] * 4 + [0.5])
    normalized = preprocessor({OBS_STATE: x, ACTION: x})
    euclidean = torch.tensor([0, 1, 2, 7])
    low, high = (torch.from_numpy(stats[ACTION][name]) for name in ("min", "max"))
    mean, std = (torch.from_numpy(stats[ACTION][name]) for name in ("mean", "std"))
    expected = 2 * (x - low) / (high - low) - 1 if mode == NormalizationMode.MIN_MAX else (x - mean) / (std + 1e-8)
    for key in (OBS_STATE, ACTION):
        assert torch.equal(normalized[key][:, 3:7], x[:, 3:7])  # bit for bit
        torch.testing.assert_close(normalized[key][:, euclidean], expected[:, euclidean])
    restored = postprocessor(normalized[ACTION])
    assert torch.equal(restored[:, 3:7], x[:, 3:7])
    torch.testing.assert_close(restored, x, rtol=1e-5, atol=1e-4)

    # Saved and loaded back through LeRobot's registry: the same steps, the same numbers.
    preprocessor.save_pretrained(tmp_path)
    postprocessor.save_pretrained(tmp_path)
    loaded_pre, loaded_post = make_pre_post_processors(config, pretrained_path=str(tmp_path))
    assert [type(step) for step in loaded_pre.steps] == [type(step) for step in preprocessor.steps]
    assert torch.equal(loaded_pre({OBS_STATE: x, ACTION: x})[ACTION], normalized[ACTION])
    assert torch.equal(loaded_post(normalized[ACTION]), restored)


@pytest.mark.parametrize("spec,dim", [("euclidean", 3), ("sphere", 4), ("euclidean:2,euclidean:1", 3)])
def test_manifolds_without_a_sphere_factor_in_a_product_keep_lerobot_s_default_pipelines(spec, dim):
    preprocessor, postprocessor = make_rfmp_pre_post_processors(config_on(spec, dim), random_stats(dim))
    names = [step._registry_name for step in (*preprocessor.steps, *postprocessor.steps)]
    assert not any(name.startswith("rfmp_") for name in names)
    assert "normalizer_processor" in names and "unnormalizer_processor" in names


# The quaternion sign check.


@pytest.mark.parametrize("spec,dim", SPACES)
def test_a_quaternion_sign_flip_in_a_training_window_names_the_episode(spec, dim):
    policy = RFMPPolicy(config_on(spec, dim))
    batch = smooth_windows(policy.config)
    policy.forward(batch)  # continuous: accepted
    quaternion = slice(3, 7) if spec == POSE else slice(0, 4)
    flipped = {key: value.clone() for key, value in batch.items()}
    flipped[ACTION][2, 5:, quaternion] *= -1  # the same orientations, the other hemisphere from frame 5 on
    with pytest.raises(ValueError, match=r"'action' change sign .* in episode 7 .*continuous_hemisphere"):
        policy.forward(flipped)
    # The fix the message gives makes the window acceptable again.
    flipped[ACTION][..., quaternion] = torch.from_numpy(continuous_hemisphere(flipped[ACTION][..., quaternion].numpy()))
    policy.forward(flipped)
    # A flip between padded frames is not data.
    flipped[ACTION][1, -1, quaternion] *= -1
    flipped[f"{ACTION}_is_pad"][1, -1] = True
    policy.forward(flipped)


# The manifold from the dataset's metadata.


@pytest.mark.parametrize(
    "config_spec,declared,expected",
    [
        (None, (POSE, POSE), POSE),
        (POSE, (POSE, None), POSE),  # an agreeing --policy.manifold
        (None, (None, None), "euclidean"),  # a dataset that declares nothing
        ("sphere", ("sphere:8", None), "sphere"),  # the same manifold, spelled with its size
    ],
)
def test_the_manifold_comes_from_the_dataset_and_the_normalization_follows_it(config_spec, declared, expected):
    config = config_on(config_spec)
    policy = RFMPPolicy(config, dataset_meta=dataset_features(*declared))
    assert policy.config.manifold == expected and policy.model.action_space.spec == expected
    preprocessor, _ = make_pre_post_processors(config, dataset_stats=random_stats(8))
    per_factor = [step for step in preprocessor.steps if isinstance(step, FactorNormalizerProcessorStep)]
    assert len(per_factor) == (expected == POSE)
    identity = expected != "euclidean"
    assert (config.normalization_mapping["ACTION"] == NormalizationMode.IDENTITY) == identity


def test_no_dataset_metadata_gives_euclidean():
    policy = RFMPPolicy(config_on(None))
    assert policy.config.manifold == "euclidean"
    assert RFMPConfig().manifold is None  # until a policy or the processors are built


def test_a_dataset_that_declares_no_manifold_trains_euclidean_and_says_so(caplog):
    with caplog.at_level(logging.WARNING):
        policy = RFMPPolicy(config_on(None), dataset_meta=dataset_features(None))
    assert policy.config.manifold == "euclidean"
    assert "declares no manifold for 'action'" in caplog.text and "--policy.manifold=sphere" in caplog.text


@pytest.mark.parametrize(
    "config_spec,declared,names",
    [
        ("sphere", (POSE, POSE), ["'sphere'", f"'{POSE}'", "'action'", "--policy.manifold"]),
        (None, (POSE, "euclidean"), [f"'{POSE}' for 'action'", "'euclidean' for 'observation.state'"]),
    ],
)
def test_a_manifold_that_disagrees_with_the_dataset_is_an_error_naming_both(config_spec, declared, names, caplog):
    with caplog.at_level(logging.ERROR), pytest.raises(ValueError) as error:
        RFMPPolicy(config_on(config_spec), dataset_meta=dataset_features(*declared))
    for name in names:
        assert name in str(error.value)
    assert f"Invalid RFMPConfig: {error.value}" in caplog.text  # what lerobot-train's terminal shows


# The policy on the product and on S^3.


@pytest.mark.parametrize("spec,dim", SPACES)
def test_policy_trains_with_ema_round_trips_a_checkpoint_and_acts_on_its_manifold(spec, dim, tmp_path):
    policy = RFMPPolicy(config_on(spec, dim, ema_decay=0.5))
    optimizer = torch.optim.Adam(policy.model.parameters(), lr=1e-2)
    batch = smooth_windows(policy.config)
    for _ in range(3):
        loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        policy.update()
    trained, averaged = policy.model.state_dict(), policy.ema_model.state_dict()
    assert int(policy.ema_updates) == 3 and any(not torch.equal(trained[k], averaged[k]) for k in trained)

    policy.save_pretrained(tmp_path)
    loaded = RFMPPolicy.from_pretrained(tmp_path)
    assert loaded.config.manifold == spec and int(loaded.ema_updates) == 3
    for key, value in policy.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key

    states = points(spec, dim, 3, 6, seed=4, dtype=torch.float32)
    for solver in FIXED_STEP_SOLVERS:
        for temperature in (0.0, 0.25, 1.0):
            actions = {}
            for name, p in (("saved", policy), ("loaded", loaded)):
                p.config.ode_solver, p.config.sampling_temperature = solver, temperature
                p.eval().reset()
                torch.manual_seed(0)
                actions[name] = torch.stack([p.select_action({OBS_STATE: states[:, k]}) for k in range(6)])
                assert p.model.action_space.check_point(actions[name], atol=1e-5) == (True, None)
            assert torch.equal(actions["saved"], actions["loaded"]), (solver, temperature)
    loaded.config.ode_solver = "dopri5"
    loaded.reset()
    with pytest.raises(ValueError, match="'dopri5' solver only integrates on Euclidean"):
        loaded.select_action({OBS_STATE: states[:, 0]})


def test_the_model_card_describes_a_pose_space_as_position_and_orientation():
    from lerobot_rfmp.hub.model_card import _manifold_description

    description = _manifold_description(config_on(POSE))
    assert description.startswith("position/orientation space R^3 x S^3 x R^1")
    assert "position in R^3" in description and "unit quaternion" in description
    assert _manifold_description(config_on("euclidean:2,sphere:3", 5)) == "product manifold R^2 x S^2"


def test_the_model_card_names_the_per_factor_normalization_and_the_manifold_flag():
    from lerobot_rfmp.hub.model_card import policy_model_card

    card = str(policy_model_card(RFMPPolicy(config_on(POSE)), "local/sshape_poses"))
    assert "| `action` | output | `(8,)` | MIN_MAX on the Euclidean factors, none on the sphere factors |" in card
    assert f"--policy.manifold={POSE} " in card


# One real run through LeRobot's command lines.


def write_pose_dataset(root, episodes: int = 3, every: int = 2):
    """A LeRobotDataset of LASA Sshape poses written with LeRobot's own API, the manifold in its metadata."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_rfmp.lasa import load_demonstrations

    demos = load_demonstrations("Sshape", "pose")
    names = ["x", "y", "z", "qw", "qx", "qy", "qz", "gripper"]
    vector = with_manifold({"dtype": "float32", "shape": (8,), "names": names}, POSE)
    dataset = LeRobotDataset.create(
        "local/sshape_poses", fps=demos.fps, features={OBS_STATE: vector, ACTION: vector}, root=root, use_videos=False
    )
    try:
        for states in demos.positions[:episodes, ::every].astype(np.float32):
            for state, action in zip(states, np.concatenate([states[1:], states[-1:]]), strict=True):
                dataset.add_frame({OBS_STATE: state, ACTION: action, "task": demos.task})
            dataset.save_episode()
    finally:
        dataset.finalize()
    return root, demos.positions[0, 0].copy()


@pytest.mark.slow
def test_lerobot_train_then_lerobot_eval_on_poses(tmp_path):
    root, start = write_pose_dataset(tmp_path / "dataset")
    train_dir = tmp_path / "train"
    run(
        BIN / "lerobot-train",
        *("--policy.type=rfmp", f"--policy.manifold={POSE}", "--policy.device=cpu", "--policy.push_to_hub=false"),
        *("--dataset.repo_id=local/sshape_poses", f"--dataset.root={root}", f"--output_dir={train_dir}"),
        *("--steps=30", "--batch_size=4", "--save_freq=30", "--log_freq=10", "--env_eval_freq=0"),
        *("--num_workers=0", "--wandb.enable=false"),
    )
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    saved = json.loads((checkpoint / "config.json").read_text())
    assert saved["manifold"] == POSE and saved["factor_normalization_mapping"]["ACTION"] == "MIN_MAX"

    policy = RFMPPolicy.from_pretrained(checkpoint).eval()
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    assert isinstance(postprocessor.steps[0], FactorUnnormalizerProcessorStep)
    state = torch.as_tensor(start, dtype=torch.float32).unsqueeze(0)
    for _ in range(6):
        state = postprocessor(policy.select_action(preprocessor({OBS_STATE: state})))
        torch.testing.assert_close(state[:, 3:7].norm(dim=-1), torch.ones(1), atol=1e-5, rtol=0)

    eval_dir = tmp_path / "eval"
    run(
        BIN / "lerobot-eval",
        *(f"--policy.path={checkpoint}", "--policy.device=cpu", f"--output_dir={eval_dir}"),
        *("--env.type=lasa", "--env.variant=pose", "--env.episode_length=20"),
        *("--eval.n_episodes=1", "--eval.batch_size=1", "--eval.use_async_envs=false"),
    )
    assert json.loads((eval_dir / "eval_info.json").read_text())["overall"]["n_episodes"] == 1


@pytest.mark.parametrize("spec,state_dim,action_dim", [("euclidean", 39, 4), ("sphere", 4, 3)])
def test_one_single_factor_manifold_on_a_state_and_an_action_of_other_sizes_is_accepted(spec, state_dim, action_dim):
    """A MetaWorld-like 39-D state with a 4-D action, both declared Euclidean, is one manifold for the policy."""
    vector = {"dtype": "float32", "names": None}
    features = {
        ACTION: with_manifold({**vector, "shape": (action_dim,)}, spec),
        OBS_STATE: with_manifold({**vector, "shape": (state_dim,)}, spec),
    }
    config = RFMPConfig(
        device="cpu",
        input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (state_dim,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (action_dim,))},
    )
    assert config.resolve_manifold(features) == spec
