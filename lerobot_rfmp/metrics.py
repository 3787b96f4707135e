"""Metrics of trajectories: DTW distance, jerkiness and the fraction of actions on the manifold."""

import numpy as np
from dtaidistance import dtw_ndim


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping distance between the trajectories a (n, D) and b (m, D).

    The square root of the sum, over the pairs of points matched by the optimal warping path, of their squared
    Euclidean distance (the convention of `dtaidistance`). It is not divided by the length of the path, so it grows
    with the number of points: compare trajectories sampled alike.
    """
    # The C implementation is far faster than the pure Python default; it needs writable float64 copies.
    a, b = np.array(a, dtype=np.float64, order="C"), np.array(b, dtype=np.float64, order="C")
    return float(dtw_ndim.distance(a, b, use_c=True))


# Per-rollout metrics, the same code for every policy. A rollout is the (N, D) sequence of positions visited in the
# environment (the start included), sampled every `dt` seconds; `actions` are the (N - 1, D) raw policy outputs
# (before the environment normalizes them onto S^2).

MANIFOLDS = ("euclidean", "sphere")


def _check_manifold(manifold: str) -> None:
    if manifold not in MANIFOLDS:
        raise ValueError(f"`manifold` must be one of {MANIFOLDS}. Got {manifold!r}.")


def _as_points(points: np.ndarray, name: str, min_length: int = 1) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[0] < min_length:
        raise ValueError(f"`{name}` must have shape (N, D) with N >= {min_length}. Got {points.shape}.")
    return points


def normalized_coordinates(
    points: np.ndarray, manifold: str, low: np.ndarray | None = None, high: np.ndarray | None = None
) -> np.ndarray:
    """The coordinates in which all metrics are computed.

    On R^2 ("euclidean"): n(x) = 2 (x - low) / (high - low) - 1 per axis, where `low` and `high` are the per-axis
    minimum and maximum over all points of all demonstrations of the shape (the min-max normalization to [-1, 1]
    of the policies and of the environment's reward). On S^2 ("sphere"): n(x) = x, the unit vectors themselves
    (`low` and `high` are ignored).

    points: (..., D). Returns float64 (..., D).
    """
    _check_manifold(manifold)
    points = np.asarray(points, dtype=np.float64)
    if manifold == "sphere":
        return points
    if low is None or high is None:
        raise ValueError("On 'euclidean' the normalization needs the demonstrations' `low` and `high`.")
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    return 2.0 * (points - low) / (high - low) - 1.0


def demonstration_bounds(demonstrations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis (low, high) over all points of the demonstrations (n_demos, T, D) or (T, D)."""
    points = np.asarray(demonstrations, dtype=np.float64).reshape(-1, np.shape(demonstrations)[-1])
    return points.min(axis=0), points.max(axis=0)


def dtw_to_demonstration(rollout: np.ndarray, demonstrations: np.ndarray, demo_index: int, manifold: str) -> float:
    """DTWD: the DTW distance between a rollout and the demonstration it starts from.

    DTWD = `dtw_distance`(n(rollout), n(demonstrations[demo_index])): the square root of the sum, over the pairs
    (i, j) of the optimal warping path, of ||n(r_i) - n(d_j)||^2 (DTW with squared Euclidean local cost, by
    `dtaidistance`). The coordinates n are those of `normalized_coordinates`, with `low`/`high` taken over all
    `demonstrations`; on S^2 the local distance between unit vectors is therefore the chordal one,
    ||x - y|| = 2 sin(theta / 2) for the geodesic angle theta (within 1% of theta below 0.35 rad). The value is not
    divided by the path length: compare rollouts of the same number of steps.

    rollout: (N, D) visited positions, the start included; demonstrations: (n_demos, T, D); demo_index: the
    demonstration whose start the rollout began from (`info["demo_index"]` of the LASA environment's reset).
    """
    _check_manifold(manifold)
    demonstrations = np.asarray(demonstrations, dtype=np.float64)
    if demonstrations.ndim != 3:
        raise ValueError(f"`demonstrations` must have shape (n_demos, T, D). Got {demonstrations.shape}.")
    if not 0 <= demo_index < demonstrations.shape[0]:
        raise ValueError(f"`demo_index` must be in [0, {demonstrations.shape[0]}). Got {demo_index}.")
    rollout = _as_points(rollout, "rollout")
    low, high = demonstration_bounds(demonstrations)
    return dtw_distance(
        normalized_coordinates(rollout, manifold, low, high),
        normalized_coordinates(demonstrations[demo_index], manifold, low, high),
    )


def mean_squared_jerk(positions: np.ndarray, dt: float = 1.0) -> float:
    """MSJ: the mean over k = 0..N-4 of ||j_k||^2, with the jerk j_k = (x_{k+3} - 3 x_{k+2} + 3 x_{k+1} - x_k) / dt^3
    (the third forward difference).

    positions: (N, D), N >= 4, in the coordinates of `normalized_coordinates` (on S^2: the unit vectors in R^3);
    dt: the sampling period in seconds (1 / fps of the dataset). The unit is (normalized unit / s^3)^2. A motion
    that is polynomial of degree <= 2 in time (rest, constant velocity, constant acceleration) has MSJ = 0.
    """
    positions = _as_points(positions, "positions", min_length=4)
    if dt <= 0:
        raise ValueError(f"`dt` must be positive. Got {dt}.")
    jerk = np.diff(positions, n=3, axis=0) / dt**3
    return float(np.mean(np.sum(jerk**2, axis=-1)))


def log_dimensionless_jerk(positions: np.ndarray, dt: float = 1.0) -> float:
    """LDLJ: the log dimensionless jerk of Balasubramanian et al. (2015), velocity-based form.

        LDLJ = -ln( (T^3 / v_peak^2) * sum_k ||j_k||^2 dt )

    over the whole given sequence: the duration T = (N - 1) dt, the peak speed v_peak = max_k ||x_{k+1} - x_k|| / dt
    (first differences), and the jerk j_k = third forward difference / dt^3 as in `mean_squared_jerk` (the sum
    times dt approximates the integral of the squared jerk magnitude). The value is dimensionless and exactly
    invariant to the choice of `dt` and to a uniform scaling of the positions. It is always negative for a real
    motion; higher (closer to 0) is smoother. A minimum-jerk point-to-point motion has -ln(204.8) = -5.32 in the
    continuum limit. Duration matters (T^3): compare rollouts of the same number of steps (the same episode length),
    as the reproduction does; rest at the goal adds duration but no jerk.

    positions: (N, D), N >= 4, in the coordinates of `normalized_coordinates` (on S^2 the unit-vector coordinates
    in R^3; the per-axis normalization on R^2 is not isotropic, so it changes the value slightly). Returns +inf
    for a motion without jerk (e.g. constant velocity); a sequence without any motion (v_peak = 0) raises
    ValueError.
    """
    positions = _as_points(positions, "positions", min_length=4)
    if dt <= 0:
        raise ValueError(f"`dt` must be positive. Got {dt}.")
    duration = (positions.shape[0] - 1) * dt
    peak_speed = float(np.max(np.linalg.norm(np.diff(positions, axis=0), axis=-1))) / dt
    if peak_speed == 0.0:
        raise ValueError("The log dimensionless jerk is undefined for a sequence without motion (peak speed 0).")
    jerk = np.diff(positions, n=3, axis=0) / dt**3
    squared_jerk_integral = float(np.sum(jerk**2)) * dt
    if squared_jerk_integral == 0.0:
        return float("inf")
    return float(-np.log(duration**3 / peak_speed**2 * squared_jerk_integral))


def fraction_on_manifold(actions: np.ndarray, manifold: str, atol: float = 1e-3) -> float:
    """The fraction of actions that lie on the manifold.

    On R^2 every finite action is on the manifold; on S^2 an action a is on it when | ||a|| - 1 | <= atol (the
    default 1e-3 is RFMPConfig.manifold_atol). Non-finite actions are never on it. Compute it on the raw policy
    outputs, before the LASA environment normalizes them onto S^2.

    actions: (N, D) with N >= 1.
    """
    _check_manifold(manifold)
    actions = _as_points(actions, "actions")
    finite = np.all(np.isfinite(actions), axis=-1)
    if manifold == "euclidean":
        return float(np.mean(finite))
    with np.errstate(invalid="ignore"):
        on_sphere = np.abs(np.linalg.norm(actions, axis=-1) - 1.0) <= atol
    return float(np.mean(finite & on_sphere))


def rollout_metrics(
    rollout: np.ndarray,
    actions: np.ndarray,
    demonstrations: np.ndarray,
    demo_index: int,
    manifold: str,
    dt: float,
) -> dict[str, float]:
    """All per-rollout metrics of one episode: {"dtwd", "ldlj", "mean_squared_jerk", "fraction_on_manifold"}.

    rollout: (N, D) visited positions (start included); actions: (N - 1, D) raw policy outputs; demonstrations:
    (n_demos, T, D) of the shape, in the environment's units (mm on R^2, unit vectors on S^2); demo_index: the
    demonstration the rollout started from; dt: the sampling period (1 / fps). The jerk metrics use the
    coordinates of `normalized_coordinates`, like DTWD.
    """
    rollout = _as_points(rollout, "rollout", min_length=4)
    low, high = demonstration_bounds(demonstrations)
    normalized = normalized_coordinates(rollout, manifold, low, high)
    return {
        "dtwd": dtw_to_demonstration(rollout, demonstrations, demo_index, manifold),
        "ldlj": log_dimensionless_jerk(normalized, dt),
        "mean_squared_jerk": mean_squared_jerk(normalized, dt),
        "fraction_on_manifold": fraction_on_manifold(actions, manifold),
    }
