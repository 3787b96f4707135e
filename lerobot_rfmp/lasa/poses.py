"""Orientations on S^3 and full poses on R^3 x S^3 x R, made from the planar LASA demonstrations.

For the planar demonstrations p_k = (x_k, y_k) of one shape (millimetres, k = 0..T-1, every one ending at the
origin), over all points of all its demonstrations:

1. **Height.** z_k = R_xy L_k / L_max, with L_k = sum_{j >= k} ||p_{j+1} - p_j|| the path length still to go
   (L_{T-1} = 0), L_max the largest L_0 of the shape's demonstrations and R_xy the largest ||p_k||. The lifted path
   P_k = (x_k, y_k, z_k) (millimetres) descends while it draws the shape and ends at the goal P = 0; the height
   also separates the points where a planar path crosses itself.
2. **Orientation.** v_k = ORIENTATION_RADIUS P_k / R, with R the largest ||P_k||, and

       q_k = Q_GOAL exp(v_k),   exp(v) = (cos |v|, sin(|v|) v / |v|)   (Hamilton's product, q = (w, x, y, z)),

   which is the Riemannian exponential map of S^3 at Q_GOAL of the tangent vector Q_GOAL (0, v_k): q_k is at the
   geodesic distance |v_k| <= ORIENTATION_RADIUS = 1 rad from Q_GOAL, a rotation of at most 2 rad away from the
   goal orientation, well below pi (no wrap-around: <q_k, Q_GOAL> = cos |v_k| > 0). Q_GOAL = (0, 1, 0, 0), the
   half turn about x (a tool that points down), so the w coordinate changes sign along the paths: the data keeps
   the hemisphere continuous, not w >= 0. Every demonstration ends at Q_GOAL exactly (v = 0 there).
3. **Hemisphere.** Each episode's quaternions go through `continuous_hemisphere` (a sample is negated where its
   dot product with the previous one is negative); with steps far below pi / 2 it changes nothing here, and it
   guarantees consecutive dot products > 0.
4. **Gripper.** g_k = smoothstep(d_k / (GRIPPER_CLOSING_RADIUS R)), with d_k = min_{j <= k} ||P_j|| the closest
   the path has come to the goal so far and smoothstep(u) = 3 u^2 - 2 u^3 on [0, 1], 1 beyond: open (1) far from
   the goal, closing smoothly within GRIPPER_CLOSING_RADIUS = 15 % of the largest distance to the goal (over the
   last 9 to 33 % of the steps, 16 % for the median shape), closed (0) at the goal, and never opening again (the
   running minimum: the distance itself is not monotone on every shape).

The "orientation" variant is q_k alone (4-D, policy manifold "sphere"); the "pose" variant is
[x, y, z, qw, qx, qy, qz, gripper] = [P_k, q_k, g_k] (8-D, policy manifold "euclidean:3,sphere:4,euclidean:1"),
whose goal is [0, 0, 0, 0, 1, 0, 0, 0].
"""

import numpy as np

from lerobot_rfmp.geometry.quaternions import (
    continuous_hemisphere,
    quaternion_conjugate,
    quaternion_exp,
    quaternion_log,
    quaternion_multiply,
)

Q_GOAL = np.array([0.0, 1.0, 0.0, 0.0])
"""The goal orientation (w, x, y, z): the half turn about the x axis."""
Q_GOAL.flags.writeable = False

ORIENTATION_RADIUS = 1.0
"""The largest geodesic distance on S^3 from the goal orientation, in radians (a rotation of twice that angle)."""

GRIPPER_CLOSING_RADIUS = 0.15
"""The gripper closes within this fraction of the largest distance to the goal."""

POSE_VARIANTS: tuple[str, ...] = ("orientation", "pose")
"""The LASA variants built here."""

POSE_SPEC = "euclidean:3,sphere:4,euclidean:1"
"""The policy manifold of the "pose" variant: position (mm), unit quaternion (w, x, y, z), gripper."""

AXIS_NAMES: dict[str, list[str]] = {
    "orientation": ["qw", "qx", "qy", "qz"],
    "pose": ["x", "y", "z", "qw", "qx", "qy", "qz", "gripper"],
}


def lift(planar: np.ndarray) -> np.ndarray:
    """The lifted paths P (n_demos, T, 3) of planar demonstrations (n_demos, T, 2) ending at the origin (step 1)."""
    steps = np.linalg.norm(np.diff(planar, axis=1), axis=-1)
    to_go = np.concatenate([np.cumsum(steps[:, ::-1], axis=1)[:, ::-1], np.zeros_like(steps[:, :1])], axis=1)
    height = np.linalg.norm(planar, axis=-1).max() * to_go / to_go[:, 0].max()
    return np.concatenate([planar, height[..., None]], axis=-1)


def orientations(lifted: np.ndarray) -> np.ndarray:
    """The unit quaternions q (n_demos, T, 4) of lifted paths (n_demos, T, 3) (steps 2 and 3)."""
    tangent = ORIENTATION_RADIUS * lifted / np.linalg.norm(lifted, axis=-1).max()
    q = quaternion_multiply(Q_GOAL, quaternion_exp(tangent))
    return continuous_hemisphere(q / np.linalg.norm(q, axis=-1, keepdims=True))


def gripper(lifted: np.ndarray) -> np.ndarray:
    """The gripper openings g (n_demos, T, 1) in [0, 1] of lifted paths (n_demos, T, 3) (step 4)."""
    distance = np.linalg.norm(lifted, axis=-1, keepdims=True)
    closest = np.minimum.accumulate(distance, axis=1)
    u = np.clip(closest / (GRIPPER_CLOSING_RADIUS * distance.max()), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def pose_demonstrations(planar: np.ndarray, variant: str) -> np.ndarray:
    """The demonstrations (n_demos, T, 4) on "orientation" or (n_demos, T, 8) on "pose" of planar demonstrations
    (n_demos, T, 2) in millimetres that end at the origin."""
    if variant not in POSE_VARIANTS:
        raise ValueError(f"`variant` must be one of {POSE_VARIANTS}. Got {variant!r}.")
    lifted = lift(np.asarray(planar, dtype=np.float64))
    if variant == "orientation":
        return orientations(lifted)
    return np.concatenate([lifted, orientations(lifted), gripper(lifted)], axis=-1)


def planar_view(points: np.ndarray, variant: str) -> np.ndarray:
    """Planar coordinates (..., 2) that draw points (..., D) of "orientation" or "pose" as a LASA shape.

    On "pose": (x, y) of the position, millimetres. On "orientation": the first two coordinates of
    log(conj(Q_GOAL) q), which is v_k of step 2 (the shape, scaled to radians), for any q (sign-invariant).
    """
    points = np.asarray(points, dtype=np.float64)
    if variant == "pose":
        return points[..., :2]
    if variant == "orientation":
        return quaternion_log(quaternion_multiply(quaternion_conjugate(Q_GOAL), points))[..., :2]
    raise ValueError(f"`variant` must be one of {POSE_VARIANTS}. Got {variant!r}.")
