"""Stable RFMP (`flow_type="srfmp"`) and the uniform base distribution on spheres: the stable path, the loss and the
sampler on R^n, S^n and a product, convergence to the target's support when integrated past t = 1, the config's
errors, old checkpoints loading as RFMP, and one real `lerobot-train` + `lerobot-eval` run on the sphere."""

import json
import math
from types import SimpleNamespace

import pytest
import torch
from helpers.commands import lerobot_eval_on_lasa
from helpers.policy_inputs import make_config
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_rfmp.geometry.action_space import ActionSpace
from lerobot_rfmp.geometry.ode_solvers import FIXED_STEP_SOLVERS
from lerobot_rfmp.geometry.stable_flow import StableFlowClock, StableGeodesicPath
from lerobot_rfmp.policy.flow_matching import flow_matching_loss
from lerobot_rfmp.policy.modeling_rfmp import RFMPPolicy
from lerobot_rfmp.policy.vector_field import MLPVectorField

PRODUCT = "euclidean:2,sphere:3,euclidean:1"
SPACES = [("euclidean", 2), ("sphere", 3), (PRODUCT, 6)]
NEW_FIELDS = (
    "flow_type",
    "srfmp_position_gain",
    "srfmp_time_gain",
    "srfmp_integration_time",
    "sphere_base_distribution",
)


def stable_space(spec: str, dim: int, gains=(2.5, 2.5)) -> ActionSpace:
    return ActionSpace(spec, dim, sphere_distribution="uniform", flow_type="srfmp", stable_gains=gains)


def random_points(space: ActionSpace, *shape: int, seed: int) -> torch.Tensor:
    return space.base_distribution.sample(shape, generator=torch.Generator().manual_seed(seed))


def sampler_settings(solver: str, steps: int, integration_time: float) -> SimpleNamespace:
    return SimpleNamespace(
        ode_solver=solver, ode_steps=steps, ode_atol=1e-6, ode_rtol=1e-6, srfmp_integration_time=integration_time
    )


def srfmp_batch(config, batch_size: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    """Windows of random points on the config's manifold (no quaternion factor, so no sign check applies)."""
    space = ActionSpace(config.manifold, config.action_feature.shape[0], sphere_distribution="uniform")
    batch = {}
    for k, (key, length) in enumerate(
        ((OBS_STATE, len(config.observation_delta_indices)), (ACTION, len(config.action_delta_indices)))
    ):
        batch[key] = random_points(space, batch_size, length, seed=seed + k).float()
        batch[f"{key}_is_pad"] = torch.zeros(batch_size, length, dtype=torch.bool)
    return batch


# The stable path and the clock.


@pytest.mark.parametrize("gains", [(2.5, 2.5), (4.0, 2.0)])
@pytest.mark.parametrize("spec,dim", SPACES)
def test_the_stable_path_is_the_flow_of_its_conditional_field(spec, dim, gains):
    """x(t) from the path at tau(t) stays on the manifold, starts at x0, tends to x1, and its derivative in t is
    lambda_x Log_x(x1)."""
    space = stable_space(spec, dim, gains)
    x0, x1 = random_points(space, 64, seed=0).double(), random_points(space, 64, seed=1).double()
    clock = StableFlowClock(*gains, integration_time=1.0)
    manifold, h = space.manifold, 1e-5
    for t in (0.0, 0.3, 1.0, 2.0):
        tau = torch.full((64,), clock.pseudo_time(t), dtype=torch.float64)
        x, u = space.path.sample_location_and_conditional_flow(x0, x1, tau)
        assert space.check_point(x, atol=1e-6) == (True, None)
        after, _ = space.path.sample_location_and_conditional_flow(
            x0, x1, torch.full_like(tau, clock.pseudo_time(t + h))
        )
        before, _ = space.path.sample_location_and_conditional_flow(
            x0, x1, torch.full_like(tau, clock.pseudo_time(max(t - h, 0.0)))
        )
        derivative = (manifold.logmap(x, after) - manifold.logmap(x, before)) / (h + min(h, t))
        torch.testing.assert_close(derivative, u, atol=1e-4, rtol=1e-3)  # one-sided at t = 0
        if t == 0.0:
            torch.testing.assert_close(x, x0)
        expected_distance = math.exp(-gains[0] * t) * manifold.dist(x0, x1)
        torch.testing.assert_close(manifold.dist(x, x1), expected_distance, atol=1e-7, rtol=1e-6)


def test_the_clock_takes_a_first_step_of_one_over_the_position_gain_then_equal_steps_to_its_end():
    clock = StableFlowClock(2.5, 2.0, integration_time=1.6)
    assert clock.step_sizes(1) == (0.4,)
    assert clock.step_sizes(2) == pytest.approx((0.4, 1.2))
    assert clock.step_sizes(5) == pytest.approx((0.4, 0.3, 0.3, 0.3, 0.3))
    assert sum(clock.step_sizes(10)) == pytest.approx(1.6)
    assert clock.pseudo_time(0.0) == 0 and clock.pseudo_time(0.5) == pytest.approx(1 - math.exp(-1.0))


# Convergence to the support past t = 1.


class NearestSupportField:
    """A hand-made SRFMP field: lambda_x Log_x(y) toward the nearest of the support points, at every tau."""

    def __init__(self, space: ActionSpace, support: torch.Tensor, gain: float):
        self.space, self.support, self.gain = space, support, gain
        self.times: tuple[float, ...] = ()

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        manifold = self.space.manifold
        distances = torch.stack([manifold.dist(x, point.expand_as(x)) for point in self.support])  # (S, N, T)
        return self.support[distances.argmin(dim=0)]

    def __call__(self, x: torch.Tensor, t: float) -> torch.Tensor:
        chunks = x.view(x.shape[0], -1, self.space.dim)
        return (self.gain * self.space.manifold.logmap(chunks, self.nearest(chunks))).flatten(1)

    def at_grid(self, x: torch.Tensor, index: int) -> torch.Tensor:
        assert 0 <= self.times[index] < 1  # evaluated at pseudo-times, never at or past tau = 1
        return self(x, self.times[index])

    def prepare(self, times):
        self.times = tuple(times)
        return self


# How much one step of each method shrinks the distance to y under dx/dt = lambda Log_x(y), with z = lambda h: every
# stage lies on the geodesic from x to y, so this holds on every manifold, not only on R^n.
CONTRACTION = {
    "euler": lambda z: 1 - z,
    "midpoint": lambda z: 1 - z + z**2 / 2,
    "rk4": lambda z: 1 - z + z**2 / 2 - z**3 / 6 + z**4 / 24,
}


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
@pytest.mark.parametrize("spec,dim", SPACES)
def test_the_stable_flow_of_a_field_toward_the_support_converges_to_it_past_t_one(spec, dim, solver):
    gain = 2.5
    space = stable_space(spec, dim, (gain, gain))
    support = random_points(space, 3, seed=5)
    x0 = random_points(space, 32, 4, seed=6)
    field = NearestSupportField(space, support, gain)
    start = space.manifold.dist(x0, field.nearest(x0))
    for steps, integration_time in ((1, 1.0), (2, 1.0), (10, 1.6), (40, 5.0)):
        settings = sampler_settings(solver, steps, integration_time)
        chunks = space.sample_flow(field.prepare, x0, settings)
        assert space.check_point(chunks, atol=1e-5) == (True, None)
        clock = space.flow_clock(settings)
        # Euler's first step of 1 / lambda lands on the support; the other methods approach it step by step.
        factor = math.prod(abs(CONTRACTION[solver](gain * h)) for h in clock.step_sizes(steps))
        distance = space.manifold.dist(chunks, field.nearest(chunks))
        assert factor <= (1e-12 if solver == "euler" else 0.5)
        assert (distance <= factor * start * 1.001 + 1e-5).all(), (steps, integration_time, distance.max(), factor)


def test_a_trained_stable_field_stays_on_the_support_when_integrated_past_t_one():
    """Trained by the flow-matching loss on S^2, one target point per condition, sampled to t = 1 and to t = 3."""
    torch.manual_seed(0)
    space = stable_space("sphere", 3)
    support = torch.nn.functional.normalize(torch.tensor([[1.0, 0.0, 0.2], [-0.3, 1.0, -0.5]]), dim=-1)
    horizon, batch = 2, 128
    field = MLPVectorField(horizon * 3, condition_dim=1, hidden_dim=64, num_layers=4)
    optimizer = torch.optim.Adam(field.parameters(), lr=3e-3)
    generator = torch.Generator().manual_seed(0)
    for _ in range(500):
        condition = torch.randint(0, 2, (batch,), generator=generator)
        embedding = field.embed_condition(condition.float().unsqueeze(-1))

        def velocity(x, t, embedding=embedding):
            return space.manifold.proju(x, field(x.flatten(1), t.unsqueeze(-1), embedding).view_as(x))

        target = support[condition].unsqueeze(1).expand(batch, horizon, 3)
        loss = flow_matching_loss(velocity, space, target, torch.ones(batch, horizon), generator)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    condition = torch.arange(64) % 2
    x0 = random_points(space, 64, 1, seed=3).float().expand(64, horizon, 3)
    with torch.no_grad():
        observation = condition.float().unsqueeze(-1)
        distances = {}
        for integration_time in (1.0, 3.0):
            chunks = space.sample_flow(
                lambda times: field.condition_on(observation, times),
                x0,
                sampler_settings("euler", 10, integration_time),
            )
            assert space.check_point(chunks, atol=1e-5) == (True, None)
            distances[integration_time] = space.manifold.dist(chunks, support[condition].unsqueeze(1).expand_as(chunks))
    # A few base samples start near the antipode of their target, where the learned field is least accurate.
    for integration_time, distance in distances.items():
        assert distance.median() < 0.03 and distance.quantile(0.9) < 0.1, (integration_time, distance)
    assert distances[3.0].median() <= distances[1.0].median() + 0.005


def test_a_share_of_the_training_pseudo_times_is_the_one_step_solves_time_zero():
    """A one-step solve evaluates the field at tau = 0 alone: about `initial_time_share` of the loss's pseudo-times
    are exactly 0, the others uniform in (0, 1); RFMP's flow times stay uniform."""
    space = stable_space("sphere", 3)
    assert space.path.initial_time_share == 0.25
    generator = torch.Generator().manual_seed(0)
    tau = space.path.sample_times(20_000, generator)
    at_start = tau == 0
    assert abs(at_start.float().mean() - 0.25) < 0.02
    assert tau.max() < 1 and abs(tau[~at_start].mean() - 0.5) < 0.02

    target = random_points(space, 4000, 1, seed=1).float().expand(4000, 2, 3)
    for flow_type, share in (("srfmp", 0.25), ("rfmp", 0.0)):
        seen = []

        def velocity(x, t, seen=seen):
            seen.append(t)
            return torch.zeros_like(x)

        flow_space = ActionSpace("sphere", 3, flow_type=flow_type)
        flow_matching_loss(velocity, flow_space, target, torch.ones(4000, 2), torch.Generator().manual_seed(0))
        assert abs((seen[0] == 0).float().mean() - share) < 0.03, flow_type


@pytest.mark.parametrize("share", [-0.1, 1.0])
def test_the_initial_time_share_must_leave_uniform_times(share):
    with pytest.raises(ValueError, match="initial_time_share"):
        StableGeodesicPath(stable_space("sphere", 3).manifold, 2.5, 2.5, share)


# The policy.


@pytest.mark.parametrize("spec,dim", SPACES)
def test_srfmp_trains_and_samples_on_the_manifold(spec, dim):
    config = make_config(spec, dim, dim, flow_type="srfmp", sphere_base_distribution="uniform", references_per_sample=4)
    policy = RFMPPolicy(config)
    assert policy.model.action_space.flow_type == "srfmp"
    batch = srfmp_batch(config)
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["flow_matching_loss"] > 0
    loss.backward()
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in policy.parameters())
    rfmp_loss, _ = RFMPPolicy(make_config(spec, dim, dim, references_per_sample=4)).forward(batch)
    assert not torch.isclose(loss, rfmp_loss)

    states = srfmp_batch(config, batch_size=3, seed=9)[OBS_STATE][:, :5]
    solvers = [*FIXED_STEP_SOLVERS, *(["dopri5"] if spec == "euclidean" else [])]
    for solver in solvers:
        for steps, integration_time in ((1, 1.0), (2, 1.0), (10, 1.6)):
            policy.config.ode_solver, policy.config.ode_steps = solver, steps
            policy.config.srfmp_integration_time = integration_time
            policy.eval().reset()
            actions = torch.stack([policy.select_action({OBS_STATE: states[:, k]}) for k in range(5)])
            assert policy.model.action_space.check_point(actions, atol=1e-5) == (True, None), solver


def test_the_uniform_base_distribution_covers_the_sphere_and_shrinks_to_the_pole_with_the_temperature():
    space = ActionSpace(PRODUCT, 6, sphere_distribution="uniform")
    generator = torch.Generator().manual_seed(0)
    samples = space.base_distribution.sample((20000,), generator=generator, dtype=torch.float64)
    sphere = samples[:, 2:5]
    torch.testing.assert_close(sphere.norm(dim=-1), torch.ones(20000, dtype=torch.float64))
    torch.testing.assert_close(sphere.mean(dim=0), torch.zeros(3, dtype=torch.float64), atol=0.02, rtol=0)
    # Uniform on S^2: every coordinate is uniform on [-1, 1] (Archimedes), so its variance is 1/3.
    torch.testing.assert_close(sphere.var(dim=0), torch.full((3,), 1 / 3, dtype=torch.float64), atol=0.01, rtol=0)
    wrapped = ActionSpace(PRODUCT, 6).base_distribution.sample((20000,), generator=generator)[:, 2:5]
    assert wrapped[:, -1].mean() > 0.7  # the wrapped Gaussian stays near the pole
    pole = torch.tensor([0.0, 0.0, 1.0])
    at_zero = space.base_distribution.sample((100,), temperature=0.0, generator=generator)
    torch.testing.assert_close(at_zero[:, 2:5], pole.expand(100, 3), atol=1e-6, rtol=0)
    half = space.base_distribution.sample((2000,), temperature=0.5, generator=generator)[:, 2:5]
    assert (space.manifold.manifolds[1].dist(half, pole.expand_as(half)) <= math.pi / 2 + 1e-4).all()


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"flow_type": "stable"}, r"`flow_type` must be one of \('rfmp', 'srfmp'\)"),
        ({"sphere_base_distribution": "vmf"}, "`sphere_base_distribution` must be one of"),
        ({"srfmp_position_gain": 0.0}, "`srfmp_position_gain` must be > 0"),
        ({"srfmp_time_gain": float("nan")}, "`srfmp_time_gain` must be a finite number"),
        ({"flow_type": "srfmp", "srfmp_integration_time": 0.3}, r"`srfmp_integration_time` \(0.3\) must be at least"),
    ],
)
def test_srfmp_config_errors_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_config("sphere", **kwargs)


def test_the_integration_time_is_checked_again_when_it_changes_after_the_policy_is_built():
    policy = RFMPPolicy(make_config("sphere", flow_type="srfmp"))
    policy.eval()
    policy.config.srfmp_integration_time = 0.1
    with pytest.raises(ValueError, match="`srfmp_integration_time`"):
        policy.select_action({OBS_STATE: torch.tensor([[0.0, 0.0, 1.0]])})
    policy.config.srfmp_integration_time = 1.0
    policy.config.flow_type = "rfmp"
    with pytest.raises(ValueError, match="flow_type"):
        policy.select_action({OBS_STATE: torch.tensor([[0.0, 0.0, 1.0]])})


@pytest.mark.parametrize("flow_type", ["rfmp", "srfmp"])
def test_a_checkpoint_loads_with_its_flow_and_one_without_the_new_fields_loads_as_rfmp(flow_type, tmp_path):
    policy = RFMPPolicy(make_config("sphere", flow_type=flow_type, references_per_sample=4))
    policy.save_pretrained(tmp_path)
    config_file = tmp_path / "config.json"
    saved = json.loads(config_file.read_text())
    assert saved["flow_type"] == flow_type
    if flow_type == "rfmp":  # a checkpoint written before SRFMP existed
        config_file.write_text(json.dumps({k: v for k, v in saved.items() if k not in NEW_FIELDS}))
    loaded = RFMPPolicy.from_pretrained(tmp_path)
    assert loaded.config.flow_type == flow_type
    assert loaded.config.sphere_base_distribution == "wrapped_gaussian"
    states = srfmp_batch(policy.config, batch_size=2, seed=4)[OBS_STATE][:, :4]
    actions = {}
    for name, p in (("saved", policy), ("loaded", loaded)):
        p.eval().reset()
        torch.manual_seed(0)
        actions[name] = torch.stack([p.select_action({OBS_STATE: states[:, k]}) for k in range(4)])
    assert torch.equal(actions["saved"], actions["loaded"])


@pytest.mark.slow
def test_lerobot_train_then_lerobot_eval_with_srfmp_on_the_sphere(rfmp_checkpoint, tmp_path):
    checkpoint = rfmp_checkpoint("sphere", "--policy.flow_type=srfmp", "--policy.sphere_base_distribution=uniform")
    saved = json.loads((checkpoint / "config.json").read_text())
    assert saved["flow_type"] == "srfmp" and saved["sphere_base_distribution"] == "uniform"
    flags = ("--policy.ode_steps=2", "--policy.srfmp_integration_time=1.6")
    lerobot_eval_on_lasa(checkpoint, tmp_path / "eval", "sphere", *flags, "--env.episode_length=40")
    loaded = RFMPPolicy.from_pretrained(checkpoint)
    assert loaded.config.flow_type == "srfmp" and loaded.model.action_space.flow_type == "srfmp"


def test_the_config_s_initial_time_share_reaches_the_stable_path():
    config = make_config(manifold="sphere", flow_type="srfmp", srfmp_initial_time_share=0.5)
    assert ActionSpace.from_config(config).path.initial_time_share == 0.5
    with pytest.raises(ValueError, match="srfmp_initial_time_share"):
        make_config(manifold="sphere", flow_type="srfmp", srfmp_initial_time_share=1.0)
