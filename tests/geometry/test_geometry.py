"""Manifolds, the geodesic path, base distributions and ODE solvers, in float64 over several seeds."""

import geoopt
import pytest
import torch

from lerobot_rfmp.geometry.action_space import ActionSpace
from lerobot_rfmp.geometry.base_distributions import ManifoldBaseDistribution
from lerobot_rfmp.geometry.geodesic_path import GeodesicProbabilityPath
from lerobot_rfmp.geometry.manifolds import check_point_on_manifold, is_euclidean, make_manifold, parse_manifold_spec
from lerobot_rfmp.geometry.ode_solvers import FIXED_STEP_SOLVERS, GeodesicSteps, sample_flow, solve_flow, time_grid

SPECS = [("euclidean", 2), ("sphere", 3), ("euclidean:3,sphere:4,euclidean:1", 8)]


def random_points(spec: str, dim: int, n: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return ManifoldBaseDistribution(spec, dim, sphere_sigma=1.0).sample((n,), generator=generator, dtype=torch.float64)


@pytest.mark.parametrize("spec,dim", SPECS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_manifold_properties(spec, dim, seed):
    manifold = make_manifold(spec, dim)
    x, y = random_points(spec, dim, 64, seed), random_points(spec, dim, 64, seed + 100)
    torch.testing.assert_close(manifold.projx(x), x)
    u = manifold.logmap(x, y)
    torch.testing.assert_close(manifold.proju(x, u), u)  # tangent
    torch.testing.assert_close(manifold.expmap(x, u), y)  # exp(log) round trip
    torch.testing.assert_close(manifold.logmap(x, x), torch.zeros_like(x))
    torch.testing.assert_close(manifold.dist(x, manifold.expmap(x, 0.1 * u)), 0.1 * manifold.dist(x, y))


def test_sphere_distance_is_accurate_at_small_angles():
    sphere = make_manifold("sphere", 3)
    x = torch.tensor([0.0, 0.0, 1.0])
    for angle in (1e-2, 1e-3, 1e-4):
        y = torch.tensor([torch.sin(torch.tensor(angle)), 0.0, torch.cos(torch.tensor(angle))])
        assert sphere.dist(x, y).item() == pytest.approx(angle, rel=1e-3)
        assert sphere.logmap(x, y).norm().item() == pytest.approx(angle, rel=1e-3)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sphere_exponential_map_is_geoopt_s_at_every_step_length(dtype):
    sphere, reference = make_manifold("sphere", 3), geoopt.Sphere()
    x = random_points("sphere", 3, 256, 0).to(dtype)
    eps = torch.finfo(dtype).eps
    for length in (0.0, 1e-9, 1e-5, 1e-2, 1.0, 3.0):  # geoopt retracts below 1e-4 (float32) / 1e-7 (float64)
        u = reference.proju(x, length * torch.randn(256, 3, dtype=dtype, generator=torch.Generator().manual_seed(1)))
        torch.testing.assert_close(sphere.proju(x, u), reference.proju(x, u), atol=8 * eps, rtol=0)
        y = sphere.expmap(x, u)
        torch.testing.assert_close(y, reference.expmap(x, u), atol=8 * eps, rtol=0)
        assert (y.norm(dim=-1) - 1).abs().max() <= 8 * eps
    torch.testing.assert_close(sphere.expmap(x, torch.zeros_like(x)), x, atol=0, rtol=0)


def test_sphere_parallel_transport_is_an_isometry_along_the_geodesic():
    sphere = make_manifold("sphere", 3)
    x, y = random_points("sphere", 3, 32, 0), random_points("sphere", 3, 32, 1)
    v = sphere.proju(x, torch.randn(32, 3, dtype=torch.float64))
    w = sphere.transp(x, y, v)
    torch.testing.assert_close((w * y).sum(-1), torch.zeros(32, dtype=torch.float64))
    torch.testing.assert_close(w.norm(dim=-1), v.norm(dim=-1))
    # The geodesic's own velocity is transported to the velocity at the end point.
    torch.testing.assert_close(sphere.transp(x, y, sphere.logmap(x, y)), -sphere.logmap(y, x))


@pytest.mark.parametrize("spec,dim", SPECS)
def test_geodesic_path_velocity_matches_finite_differences(spec, dim):
    path = GeodesicProbabilityPath(make_manifold(spec, dim))
    x0, x1 = random_points(spec, dim, 32, 0), random_points(spec, dim, 32, 1)
    t = torch.linspace(0.01, 0.99, 32, dtype=torch.float64)
    xt, ut = path.sample_location_and_conditional_flow(x0, x1, t)
    h = 1e-6
    finite_difference = (path.compute_xt(x0, x1, t + h) - path.compute_xt(x0, x1, t - h)) / (2 * h)
    torch.testing.assert_close(ut, finite_difference, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(path.compute_xt(x0, x1, torch.zeros_like(t)), x0)
    torch.testing.assert_close(path.compute_xt(x0, x1, torch.ones_like(t)), x1)
    ok, reason = check_point_on_manifold(xt, spec, atol=1e-9)
    assert ok, reason


def test_euclidean_path_is_the_straight_line():
    path = GeodesicProbabilityPath(make_manifold("euclidean", 2))
    x0, x1 = torch.randn(16, 2, dtype=torch.float64), torch.randn(16, 2, dtype=torch.float64)
    t = torch.rand(16, dtype=torch.float64)
    xt, ut = path.sample_location_and_conditional_flow(x0, x1, t)
    torch.testing.assert_close(xt, (1 - t[:, None]) * x0 + t[:, None] * x1)
    torch.testing.assert_close(ut, x1 - x0)


def test_wrapped_gaussian_base_distribution_statistics():
    base = ManifoldBaseDistribution("sphere", 3, sphere_sigma=0.5)
    samples = base.sample((20000,), generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    torch.testing.assert_close(samples.norm(dim=-1), torch.ones(20000, dtype=torch.float64))
    pole = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    tangent = make_manifold("sphere", 3).logmap(pole.expand_as(samples), samples)
    # Log at the pole gives back the tangent Gaussian (sigma * eps, 0).
    assert tangent[:, 2].abs().max() < 1e-9
    assert tangent[:, :2].std(dim=0).tolist() == pytest.approx([0.5, 0.5], rel=0.03)
    assert tangent[:, :2].mean(dim=0).abs().max() < 0.02


def test_gaussian_base_distribution_statistics():
    samples = ManifoldBaseDistribution("euclidean", 2).sample((20000,), generator=torch.Generator().manual_seed(0))
    assert samples.std(dim=0).tolist() == pytest.approx([1.0, 1.0], rel=0.03)
    assert samples.mean(dim=0).abs().max() < 0.03


@pytest.mark.parametrize("temperature", [0.5, 0.0])
def test_temperature_scales_the_base_spread_about_its_mean(temperature):
    generator = torch.Generator().manual_seed(0)
    base = ManifoldBaseDistribution("euclidean:2,sphere:3", 5, euclidean_sigma=1.0, sphere_sigma=0.5)
    samples = base.sample((20000,), temperature=temperature, generator=generator, dtype=torch.float64)
    assert samples[:, :2].std(dim=0).tolist() == pytest.approx([temperature] * 2, rel=0.03, abs=1e-12)
    pole = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(20000, 3)
    tangent = make_manifold("sphere", 3).logmap(pole, samples[:, 2:])
    assert tangent[:, :2].std(dim=0).tolist() == pytest.approx([0.5 * temperature] * 2, rel=0.03, abs=1e-12)
    torch.testing.assert_close(samples[:, 2:].norm(dim=-1), torch.ones(20000, dtype=torch.float64))


def test_product_base_distribution_samples_each_factor():
    samples = random_points("euclidean:3,sphere:4,euclidean:1", 8, 100, 0)
    torch.testing.assert_close(samples[:, 3:7].norm(dim=-1), torch.ones(100, dtype=torch.float64))
    assert isinstance(make_manifold("euclidean:3,sphere:4,euclidean:1", 8), geoopt.ProductManifold)


@pytest.mark.parametrize("spec,dim", SPECS)
@pytest.mark.parametrize("method", FIXED_STEP_SOLVERS)
def test_fixed_step_solvers_follow_the_conditional_flow_to_the_data(spec, dim, method):
    manifold = make_manifold(spec, dim)
    path = GeodesicProbabilityPath(manifold)
    x0, x1 = random_points(spec, dim, 16, 0), random_points(spec, dim, 16, 1)

    def field(t, x):
        return path.compute_conditional_flow(x0, x1, torch.full((16,), t, dtype=x0.dtype), x)

    torch.testing.assert_close(solve_flow(field, x0, manifold, method, num_steps=10), x1, atol=1e-8, rtol=1e-8)


def test_solver_trajectory_runs_from_the_base_sample_to_the_solution_on_the_manifold():
    sphere = make_manifold("sphere", 3)
    path = GeodesicProbabilityPath(sphere)
    x0, x1 = random_points("sphere", 3, 8, 0), random_points("sphere", 3, 8, 1)

    def field(t, x):
        return path.compute_conditional_flow(x0, x1, torch.full((8,), t, dtype=x0.dtype), x)

    trajectory = solve_flow(field, x0, sphere, "midpoint", num_steps=5, return_trajectory=True)
    assert trajectory.shape == (6, 8, 3)
    torch.testing.assert_close(trajectory[0], x0)
    torch.testing.assert_close(trajectory[-1], solve_flow(field, x0, sphere, "midpoint", num_steps=5))
    torch.testing.assert_close(trajectory.norm(dim=-1), torch.ones(6, 8, dtype=trajectory.dtype))
    # Along the geodesic flow each step covers a fifth of the way.
    torch.testing.assert_close(sphere.dist(x0, trajectory[1]), sphere.dist(x0, x1) / 5)
    with pytest.raises(ValueError, match="fixed-step"):
        solve_flow(lambda t, x: -x, torch.ones(1, 2), make_manifold("euclidean", 2), "dopri5", return_trajectory=True)


def test_rk4_is_more_accurate_than_euler_on_a_rotation_field():
    sphere = make_manifold("sphere", 3)
    axis = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    x0 = torch.nn.functional.normalize(torch.tensor([[1.0, 0.0, 0.5]], dtype=torch.float64), dim=-1)

    def rotation(t, x):  # the rotation about z by an angle t^2: exact solution angle 1
        return 2 * t * torch.linalg.cross(axis.expand_as(x), x)

    exact = torch.tensor([[torch.cos(torch.tensor(1.0)), torch.sin(torch.tensor(1.0)), 0.5]], dtype=torch.float64)
    exact = torch.nn.functional.normalize(exact, dim=-1)
    errors = {m: (solve_flow(rotation, x0, sphere, m, num_steps=10) - exact).norm().item() for m in FIXED_STEP_SOLVERS}
    assert errors["rk4"] < errors["midpoint"] < errors["euler"]
    assert errors["rk4"] < 1e-4


def test_dopri5_solves_a_euclidean_ode():
    manifold = make_manifold("euclidean", 2)
    x0 = torch.tensor([[1.0, -2.0]])
    x1 = solve_flow(lambda t, x: -x, x0, manifold, "dopri5", atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(x1, x0 * torch.exp(torch.tensor(-1.0)), atol=1e-4, rtol=1e-4)


def test_dopri5_refuses_a_sphere():
    with pytest.raises(ValueError, match="Euclidean"):
        solve_flow(lambda t, x: x, torch.tensor([[0.0, 0.0, 1.0]]), make_manifold("sphere", 3), "dopri5")


@pytest.mark.parametrize("method", FIXED_STEP_SOLVERS)
def test_a_fixed_step_solve_evaluates_the_field_at_its_time_grid_in_order(method):
    seen = []
    solve_flow(
        lambda t, x: seen.append(t) or torch.zeros_like(x), torch.zeros(1, 2), make_manifold("euclidean", 2), method, 4
    )
    grid = time_grid(method, 4)
    assert seen == sorted(seen) and set(seen) == set(grid)
    assert len(seen) == 4 * {"euler": 1, "midpoint": 2, "rk4": 4}[method]
    assert grid[:: len(grid) // 4] == tuple(k / 4 for k in range(4))  # each step's first stage at its start


@pytest.mark.parametrize("spec,dim", [*SPECS, ("sphere:3,euclidean:2,sphere:2", 7), ("euclidean:2,euclidean:1", 3)])
def test_the_sampler_s_geometry_computes_the_maps_of_the_manifold(spec, dim):
    manifold, geometry = make_manifold(spec, dim), ActionSpace(spec, dim).chunk_geometry
    x, y = random_points(spec, dim, 12, seed=0).view(3, 4, dim), random_points(spec, dim, 12, seed=1).view(3, 4, dim)
    u, v = manifold.proju(x, torch.randn_like(x)), manifold.proju(y, torch.randn_like(y))
    ambient = torch.randn_like(x)
    assert geometry.is_euclidean == isinstance(manifold, geoopt.Euclidean)
    torch.testing.assert_close(geometry.step(x, u, 0.3), GeodesicSteps(manifold).step(x, u, 0.3))
    torch.testing.assert_close(geometry.expmap(x, u), manifold.expmap(x, u))
    torch.testing.assert_close(geometry.logmap(x[:, :1], y), manifold.logmap(x[:, :1], y))  # broadcast, as the refit
    torch.testing.assert_close(geometry.transp(y, x, v), manifold.transp(y, x, v))
    torch.testing.assert_close(geometry.proju(x, ambient), manifold.proju(x, ambient))
    torch.testing.assert_close(geometry.projx(1.5 * x), manifold.projx(1.5 * x))


class RecordingField:
    """A `GridVectorField` that records how the sampler calls it and does not move the points."""

    def __init__(self, grid):
        self.grid, self.calls = grid, []

    def __call__(self, x, t):
        self.calls.append(("time", t))
        return torch.zeros_like(x)

    def at_grid(self, x, index):
        self.calls.append(("grid", index))
        return torch.zeros_like(x)


def recording_fields():
    """A `prepare_field` for `sample_flow` and the fields it prepared."""
    fields = []

    def prepare(grid):
        fields.append(RecordingField(grid))
        return fields[-1]

    return prepare, fields


@pytest.mark.parametrize(
    "spec,method,trajectory,calls",
    [
        ("euclidean", "euler", False, [("grid", i) for i in range(3)]),
        ("euclidean", "euler", True, [("grid", i) for i in range(3)]),
        (
            "euclidean:1,sphere:2",
            "rk4",
            True,
            [("grid", i) for k in range(3) for i in (3 * k, 3 * k + 1, 3 * k + 1, 3 * k + 2)],
        ),
        ("sphere", "euler", False, [("grid", i) for i in range(3)]),
        ("sphere", "midpoint", False, [("grid", i) for i in range(6)]),
        ("sphere", "rk4", False, [("grid", i) for k in range(3) for i in (3 * k, 3 * k + 1, 3 * k + 1, 3 * k + 2)]),
    ],
)
def test_the_sampler_names_the_grid_times_by_index(spec, method, trajectory, calls):
    prepare, fields = recording_fields()
    x0 = torch.tensor([0.0, 0.6, 0.8]).repeat(2, 4, 1)  # 2 chunks of 4 points on every manifold here
    geometry = ActionSpace(spec, 3).chunk_geometry
    result = sample_flow(prepare, x0, geometry, method, 3, 1e-4, 1e-4, return_trajectory=trajectory)
    assert len(fields) == 1 and fields[0].grid == time_grid(method, 3) and fields[0].calls == calls
    assert result.shape == ((4,) if trajectory else ()) + x0.shape
    torch.testing.assert_close(result[-1] if trajectory else result, x0)


def test_the_sampler_runs_dopri5_at_any_time_on_r_n_only():
    prepare, fields = recording_fields()
    sample_flow(prepare, torch.zeros(2, 4, 3), ActionSpace("euclidean", 3).chunk_geometry, "dopri5", 3, 1e-4, 1e-4)
    assert fields[0].grid == () and {call[0] for call in fields[0].calls} == {"time"}
    with pytest.raises(ValueError, match="only integrates on Euclidean spaces"):
        sphere = ActionSpace("sphere", 3).chunk_geometry
        sample_flow(prepare, torch.tensor([[0.0, 0.0, 1.0]]), sphere, "dopri5", 3, 1e-4, 1e-4)
    assert is_euclidean("euclidean") and not is_euclidean("sphere") and not is_euclidean("euclidean:2,euclidean:1")


@pytest.mark.parametrize(
    "spec,dim,message",
    [
        ("torus", 2, "Unknown manifold"),
        ("sphere", 1, "at least 2"),
        ("euclidean:3,sphere", 7, "needs a size"),
        ("euclidean:3,sphere:3", 7, "total size 6"),
        ("euclidean:x", 2, "positive integer"),
        ("euclidean:2,euclidean:0", 2, "'euclidean:0' in 'euclidean:2,euclidean:0': the size must be a positive"),
    ],
)
def test_bad_manifold_specs_are_clear_errors(spec, dim, message):
    with pytest.raises(ValueError, match=message):
        parse_manifold_spec(spec, dim)


def test_check_point_on_manifold_explains():
    ok, reason = check_point_on_manifold(torch.tensor([[0.0, 0.0, 1.1]]), "sphere", atol=1e-3)
    assert not ok and "off unit norm" in reason
    ok, reason = check_point_on_manifold(torch.tensor([[float("nan"), 0.0]]), "euclidean", atol=1e-3)
    assert not ok and "NaN" in reason
