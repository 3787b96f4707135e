"""Closed-form checks of the per-rollout metrics of `lerobot_rfmp.metrics`."""

import numpy as np
import pytest

from lerobot_rfmp.lasa import load_demonstrations
from lerobot_rfmp.metrics import (
    demonstration_jerk,
    dtw_distance,
    dtw_to_demonstration,
    fraction_on_manifold,
    largest_norm_deviation,
    log_dimensionless_jerk,
    mean_squared_jerk,
    normalized_coordinates,
    rollout_metrics,
)

# The continuum LDLJ of a minimum-jerk motion: T^3 / v_peak^2 * int j^2 dt = 720 / 1.875^2 = 204.8.
MINIMUM_JERK_LDLJ = -np.log(204.8)


def minimum_jerk(n: int, amplitude: np.ndarray, duration: float = 1.0) -> tuple[np.ndarray, float]:
    """Positions (n, D) of x(t) = A (10 s^3 - 15 s^4 + 6 s^5), s = t / T, and the sampling period."""
    s = np.linspace(0.0, 1.0, n)
    profile = 10 * s**3 - 15 * s**4 + 6 * s**5
    return profile[:, None] * np.asarray(amplitude, dtype=np.float64), duration / (n - 1)


def test_ldlj_of_minimum_jerk_matches_closed_form():
    positions, dt = minimum_jerk(2001, [0.3, -0.4])
    assert log_dimensionless_jerk(positions, dt) == pytest.approx(MINIMUM_JERK_LDLJ, abs=0.01)


def test_ldlj_is_invariant_to_time_step_and_amplitude():
    positions, dt = minimum_jerk(200, [1.0, 2.0])
    reference = log_dimensionless_jerk(positions, dt)
    assert log_dimensionless_jerk(positions, 1.0) == pytest.approx(reference, rel=1e-12)
    assert log_dimensionless_jerk(37.0 * positions, dt) == pytest.approx(reference, rel=1e-12)


def test_noise_makes_ldlj_lower_and_mean_squared_jerk_higher():
    positions, dt = minimum_jerk(200, [1.0, 1.0])
    noisy = positions + np.random.default_rng(0).normal(scale=1e-3, size=positions.shape)
    assert log_dimensionless_jerk(noisy, dt) < log_dimensionless_jerk(positions, dt) - 3.0
    assert mean_squared_jerk(noisy, dt) > 10 * mean_squared_jerk(positions, dt)


def test_mean_squared_jerk_of_minimum_jerk_matches_closed_form():
    # j(t) = A / T^3 (60 - 360 s + 360 s^2); the mean of j^2 over [0, T] is 720 |A|^2 / T^6.
    positions, dt = minimum_jerk(4001, [3.0, 4.0], duration=2.0)
    assert mean_squared_jerk(positions, dt) == pytest.approx(720 * 25.0 / 2.0**6, rel=0.01)


def test_straight_line_and_constant_acceleration_have_no_jerk():
    t = np.linspace(0.0, 1.0, 50)[:, None]
    line = np.array([0.1, -0.2]) + t * np.array([1.0, 2.0])
    parabola = line + 0.5 * t**2 * np.array([-3.0, 1.0])
    for positions in (line, parabola):
        assert mean_squared_jerk(positions, dt=1.0) == pytest.approx(0.0, abs=1e-20)
    exact_line = np.arange(10, dtype=np.float64)[:, None] * np.array([[1.0, 0.0]])
    assert log_dimensionless_jerk(exact_line) == np.inf


def test_jerk_metrics_reject_bad_input():
    with pytest.raises(ValueError, match="N >= 4"):
        mean_squared_jerk(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="without motion"):
        log_dimensionless_jerk(np.ones((10, 2)))
    with pytest.raises(ValueError, match="dt"):
        mean_squared_jerk(np.zeros((10, 2)), dt=0.0)


@pytest.mark.parametrize("variant", ["euclidean", "sphere"])
def test_dtw_of_a_demonstration_to_itself_is_zero(variant):
    demos = load_demonstrations("Sshape", variant)
    assert dtw_to_demonstration(demos.positions[3], demos.positions, 3, variant) == 0.0
    assert dtw_to_demonstration(demos.positions[3], demos.positions, 2, variant) > 0.0


def test_dtw_is_computed_in_normalized_coordinates_on_the_plane():
    demos = load_demonstrations("Sshape", "euclidean")
    low = demos.positions.reshape(-1, 2).min(axis=0)
    high = demos.positions.reshape(-1, 2).max(axis=0)
    shifted = demos.positions[0] + 0.01 * (high - low)  # 0.01 of the extent = 0.02 normalized units per axis
    expected = dtw_distance(
        normalized_coordinates(shifted, "euclidean", low, high),
        normalized_coordinates(demos.positions[0], "euclidean", low, high),
    )
    assert dtw_to_demonstration(shifted, demos.positions, 0, "euclidean") == pytest.approx(expected)
    # Scaling the millimetres (and with them the bounds) leaves the normalized DTWD unchanged.
    assert dtw_to_demonstration(10 * shifted, 10 * demos.positions, 0, "euclidean") == pytest.approx(expected)


def test_dtw_on_the_sphere_uses_chordal_distance():
    # Two points per path, one rotated by theta about z: the local distance is the chord 2 sin(theta / 2).
    theta = 0.3
    a = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    rotation = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    b = a @ rotation.T
    demos = np.stack([b])
    # Optimal warping pairs (a0, b0), (a1, b1) at chord 2 sin(theta / 2) each (a1-b0 is farther).
    chord = 2 * np.sin(theta / 2)
    assert dtw_to_demonstration(a, demos, 0, "sphere") == pytest.approx(np.sqrt(2) * chord)


def test_fraction_on_manifold():
    on = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    off = np.array([[0.0, 0.0, 1.01], [0.5, 0.5, 0.5]])
    assert fraction_on_manifold(np.concatenate([on, off]), "sphere") == 0.5
    assert fraction_on_manifold(np.array([[0.0, 0.0, 1.0005]]), "sphere") == 1.0
    assert fraction_on_manifold(np.array([[0.0, 0.0, 1.0005]]), "sphere", atol=1e-4) == 0.0
    assert fraction_on_manifold(np.array([[np.nan, 0.0, 1.0]]), "sphere") == 0.0
    assert fraction_on_manifold(np.array([[5.0, -3.0], [np.inf, 0.0]]), "euclidean") == 0.5
    with pytest.raises(ValueError, match="variant"):
        fraction_on_manifold(on, "torus")


def test_largest_norm_deviation():
    actions = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.01], [0.0, 0.6, 0.7]])
    assert largest_norm_deviation(actions, "sphere") == pytest.approx(1 - np.hypot(0.6, 0.7))
    assert largest_norm_deviation(actions[:1], "sphere") == 0.0
    assert largest_norm_deviation(np.array([[5.0, -3.0]]), "euclidean") == 0.0
    assert largest_norm_deviation(np.array([[np.nan, 0.0, 1.0]]), "sphere") == float("inf")
    # On a pose only the quaternion [3:7] counts: the position and gripper are Euclidean.
    pose = np.array([[9.0, 9.0, 9.0, 0.0, 1.0, 0.0, 0.0, 5.0], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.002, 0.0]])
    assert largest_norm_deviation(pose, "pose") == pytest.approx(0.002)
    with pytest.raises(ValueError, match="variant"):
        largest_norm_deviation(actions, "torus")


def test_rollout_metrics_of_a_demonstration():
    demos = load_demonstrations("Sshape", "sphere")
    rollout = demos.positions[1]
    metrics = rollout_metrics(rollout, rollout[1:], demos.positions, 1, "sphere", dt=1.0 / demos.fps)
    assert metrics["dtwd"] == 0.0
    assert metrics["fraction_on_manifold"] == 1.0
    assert metrics["largest_norm_deviation"] < 1e-6
    assert np.isfinite(metrics["ldlj"]) and metrics["ldlj"] < 0
    assert metrics["mean_squared_jerk"] > 0
    # The same formula and coordinates for the demonstrations' own jerk: their mean ratio is 1.
    ratios = [
        rollout_metrics(d, d[1:], demos.positions, k, "sphere", dt=1.0 / demos.fps)["jerk_ratio"]
        for k, d in enumerate(demos.positions)
    ]
    assert np.mean(ratios) == pytest.approx(1.0)
    assert metrics["jerk_ratio"] == pytest.approx(
        metrics["mean_squared_jerk"] / demonstration_jerk(demos.positions, "sphere", 1.0 / demos.fps)
    )
