"""The policy's sampler, its default inference path (`ode_solvers.sample_flow` on the folded field and the action
space's `ChunkGeometry`), gives the chunks of the reference path, the general solver on the field's training forward
and geoopt's manifold (`RFMPModel.reference_sample_chunk`), to 1e-6: on R^2, S^2 and the pose, with every solver the
manifold allows, with and without a kept history, at batch size 1 and above; on the CPU and on CUDA where
`torch.cuda.is_available()` (skipped with the reason elsewhere). So does the compiled CPU sampler
(`compiled_sampler`), with RFMP's and SRFMP's clocks."""

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_rfmp.geometry.action_space import ActionSpace
from lerobot_rfmp.policy.configuration_rfmp import RFMPConfig
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
DEVICES = ["cpu", pytest.param("cuda", marks=CUDA)]
SPECS = {"euclidean": 2, "sphere": 3, "euclidean:3,sphere:4,euclidean:1": 8}
CASES = [(spec, solver) for spec, dim in SPECS.items() for solver in ActionSpace(spec, dim).solvers]


def policy_on(device: str, manifold: str, solver: str) -> RFMPPolicy:
    dim = SPECS[manifold]
    config = RFMPConfig(
        manifold=manifold,
        device=device,
        ode_solver=solver,
        context_window=4,
        input_features={OBS_STATE: PolicyFeature(FeatureType.STATE, (dim,))},
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (dim,))},
    )
    torch.manual_seed(0)
    policy = RFMPPolicy(config)
    with torch.no_grad():  # a field far from its initialization, as a trained one is
        for parameter in policy.ema_model.parameters():
            parameter.add_(0.1 * torch.randn_like(parameter))
    return policy.to(device).eval()


def states_on(manifold: str, shape: tuple[int, ...], device: str) -> torch.Tensor:
    generator = torch.Generator().manual_seed(1)
    points = 0.5 * torch.randn(*shape, SPECS[manifold], generator=generator)
    sphere = slice(0, 3) if manifold == "sphere" else slice(3, 7)
    if manifold != "euclidean":
        points[..., sphere] = torch.nn.functional.normalize(points[..., sphere].abs(), dim=-1)
    return points.to(device)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("batch_size", [1, 3])
@pytest.mark.parametrize("kept_frames", [0, 5])
@pytest.mark.parametrize(("manifold", "solver"), CASES)
def test_the_sampler_gives_the_reference_path_s_chunks(manifold, solver, kept_frames, batch_size, device, monkeypatch):
    policy = policy_on(device, manifold, solver)
    states = states_on(manifold, (kept_frames + 1, batch_size), device)
    chunks = {}
    for path in ("sampler", "compiled", "reference"):
        policy.config.compiled_sampler = path == "compiled"  # the tensor path on CUDA
        if path == "reference":
            monkeypatch.setattr(policy.ema_model, "sample_chunk", policy.ema_model.reference_sample_chunk)
        policy.reset()
        torch.manual_seed(2)  # the same base samples and context draws on both paths
        for state in states[:-1]:  # the kept history, each frame replanned from (n_action_steps = 1)
            policy.select_action({OBS_STATE: state})
        chunks[path] = policy.predict_action_chunk({OBS_STATE: states[-1]})
    assert chunks["sampler"].shape == (batch_size, policy.config.horizon, SPECS[manifold])
    torch.testing.assert_close(chunks["sampler"], chunks["reference"], atol=1e-6, rtol=0)
    torch.testing.assert_close(chunks["compiled"], chunks["reference"], atol=1e-6, rtol=0)


@pytest.mark.parametrize("ode_steps", [1, 3])
@pytest.mark.parametrize(("manifold", "solver"), [(spec, solver) for spec in SPECS for solver in ("euler", "rk4")])
def test_the_compiled_sampler_follows_the_stable_flow_s_clock(manifold, solver, ode_steps):
    policy = policy_on("cpu", manifold, solver)
    policy.config.flow_type = "srfmp"  # the clock is read at every solve; the networks are the same
    policy.config.srfmp_integration_time = 1.6
    policy.config.ode_steps = ode_steps
    policy.ema_model.action_space = ActionSpace.from_config(policy.config)
    model = policy.ema_model
    reference, context = states_on(manifold, (2, 3), "cpu").unbind(0)
    x0 = model.sample_base(3, reference).repeat(1, model.config.horizon).view(3, model.config.horizon, -1)
    with torch.no_grad():
        observation = model.observation_vector(reference, context, torch.tensor([1, 3, 4]))
        chunks = {}
        for compiled in (False, True):
            policy.config.compiled_sampler = compiled
            chunks[compiled] = model.sample_chunk(x0, observation)
    assert model.action_space.flow_clock(policy.config) is not None
    torch.testing.assert_close(chunks[True], chunks[False], atol=1e-6, rtol=0)


def test_the_compiled_sampler_without_numba_is_an_error_naming_the_extra(monkeypatch):
    from lerobot_rfmp.policy import compiled_sampler

    monkeypatch.setattr(compiled_sampler.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ImportError, match=r"compiled.*extra"):
        RFMPConfig(compiled_sampler=True).check_sampling_settings()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("manifold", list(SPECS))
def test_the_sampler_s_trajectory_is_the_reference_path_s(manifold, device):
    model = policy_on(device, manifold, "rk4").ema_model
    reference, context = states_on(manifold, (2, 2), device).unbind(0)
    x0 = model.sample_base(2, reference).repeat(1, model.config.horizon).view(2, model.config.horizon, -1)
    with torch.no_grad():
        observation = model.observation_vector(reference, context, torch.tensor([1, 3], device=device))
        sampled = model.sample_chunk(x0, observation, return_trajectory=True)
        expected = model.reference_sample_chunk(x0, observation, return_trajectory=True)
    assert sampled.shape == (model.config.ode_steps + 1, 2, model.config.horizon, SPECS[manifold])
    torch.testing.assert_close(sampled, expected, atol=1e-6, rtol=0)


def test_the_compiled_sampler_takes_small_cpu_batches_without_gradients_only():
    from lerobot_rfmp.policy.compiled_sampler import COMPILED_MAX_BATCH, compiled_solve_applies

    small, large = torch.zeros(COMPILED_MAX_BATCH, 16, 2), torch.zeros(COMPILED_MAX_BATCH + 1, 16, 2)
    with torch.no_grad():
        assert compiled_solve_applies(small, "rk4")
        assert not compiled_solve_applies(large, "rk4")
        assert not compiled_solve_applies(small, "dopri5")
        assert not compiled_solve_applies(small.double(), "euler")
    assert not compiled_solve_applies(small, "euler")  # gradients on: the tensor path


@pytest.mark.parametrize("distribution", ["wrapped_gaussian", "uniform"])
@pytest.mark.parametrize("manifold", [*SPECS, "sphere:4"])
def test_the_compiled_base_sample_is_the_base_distribution_s(manifold, distribution):
    from lerobot_rfmp.geometry.base_distributions import ManifoldBaseDistribution
    from lerobot_rfmp.policy.compiled_sampler import base_points_compiled

    dim = SPECS.get(manifold, 4)
    base = ManifoldBaseDistribution(manifold, dim, sphere_sigma=0.5, sphere_distribution=distribution)
    for temperature in (0.0, 0.5, 1.0, 1.3):
        draws = torch.randn(5, dim, generator=torch.Generator().manual_seed(2))
        expected = base.points(draws, temperature)
        torch.testing.assert_close(base_points_compiled(base, draws, temperature), expected, atol=1e-6, rtol=0)
