"""Unit quaternions in numpy, scalar first: q = (w, x, y, z), Hamilton's product (i^2 = j^2 = k^2 = ijk = -1).

A unit quaternion is a point of S^3 in R^4; q and -q are the same rotation. A rotation by the angle phi about the
unit axis n is q = (cos(phi / 2), sin(phi / 2) n), so the geodesic distance on S^3 between two quaternions is half
the angle of the rotation between them.
"""

import numpy as np


def quaternion_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton's product p q of quaternions (..., 4), broadcast over the leading dimensions."""
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], axis=-1)


def quaternion_conjugate(q: np.ndarray) -> np.ndarray:
    """(w, -x, -y, -z): the inverse of a unit quaternion."""
    return np.asarray(q, dtype=np.float64) * np.array([1.0, -1.0, -1.0, -1.0])


def quaternion_exp(v: np.ndarray) -> np.ndarray:
    """The unit quaternion (cos |v|, sin(|v|) v / |v|) of vectors v (..., 3): the exponential of the pure
    quaternion (0, v), the point at distance |v| from the identity (1, 0, 0, 0) on S^3 in the direction v. It is
    exactly the identity at v = 0 (sin(|v|) / |v| as ``np.sinc``)."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([np.cos(angle), np.sinc(angle / np.pi) * v], axis=-1)


def quaternion_log(q: np.ndarray) -> np.ndarray:
    """The inverse of `quaternion_exp` on unit quaternions (..., 4): the vector v (..., 3) with |v| <= pi / 2 of
    the hemisphere w >= 0 (q and -q give the same v, the shorter of the two)."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., :1] < 0, -q, q)
    sin = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = np.arctan2(sin, q[..., :1])
    return q[..., 1:] * (angle / np.maximum(sin, np.finfo(np.float64).tiny))


def continuous_hemisphere(q: np.ndarray) -> np.ndarray:
    """The quaternion sequences (..., T, 4) with each sample's sign flipped where its dot product with the previous
    (already flipped) sample is negative: the same rotations, with consecutive dot products >= 0. The first sample
    of each sequence keeps its sign."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-2] < 2:
        return q.copy()
    dots = np.sum(q[..., 1:, :] * q[..., :-1, :], axis=-1)
    flips = np.where(dots < 0, -1.0, 1.0)
    signs = np.concatenate([np.ones_like(flips[..., :1]), np.cumprod(flips, axis=-1)], axis=-1)
    return q * signs[..., None]


def quaternion_distance(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The geodesic distance on S^3 from p to the nearer of q and -q, arccos |<p, q>| in [0, pi / 2] (half the
    angle of the rotation between them), for unit quaternions (..., 4), broadcast.

    Computed as 2 atan2(min(|p - q|, |p + q|), max(|p - q|, |p + q|)), which equals it for unit vectors, is accurate
    at small angles (arccos is not) and is exactly 0 for q = p and q = -p.
    """
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    minus, plus = np.linalg.norm(p - q, axis=-1), np.linalg.norm(p + q, axis=-1)
    return 2.0 * np.arctan2(np.minimum(minus, plus), np.maximum(minus, plus))
