"""Central (gnomonic) projection of the planar LASA demonstrations onto the unit sphere S^2.

A planar point x (millimetres) is placed on the tangent plane z = 1 of the north pole and pushed radially onto the
sphere:

    p = (s * (x - m), 1) / ||(s * (x - m), 1)||,

with the scale s = 0.08 per millimetre (the scale of the RFMP reference code, which puts the LASA shapes about
65-70 degrees away from the pole) and m the mean of ALL points of ALL demonstrations of the dataset. One shared
centre (instead of one per demonstration) keeps the shared end point of the demonstrations shared on the sphere.

The inverse, for points of the upper hemisphere (p_z > 0), is x = m + (p_x, p_y) / (s * p_z).
"""

import numpy as np

SPHERE_SCALE = 0.08
"""Scale s of the projection, per millimetre."""


def projection_centre(positions: np.ndarray) -> np.ndarray:
    """The centre m of the projection: the mean of every point of `positions` (..., 2), in millimetres."""
    return positions.reshape(-1, 2).mean(axis=0)


def project_to_sphere(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Map planar points (..., 2) in millimetres to unit vectors (..., 3) on S^2."""
    lifted = np.concatenate([SPHERE_SCALE * (points - centre), np.ones_like(points[..., :1])], axis=-1)
    return lifted / np.linalg.norm(lifted, axis=-1, keepdims=True)


def unproject_from_sphere(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Map points (..., 3) of the upper hemisphere (z > 0) back to the plane, in millimetres."""
    if np.any(points[..., 2] <= 0):
        raise ValueError("Only points of the upper hemisphere (z > 0) have a central projection on the plane.")
    return centre + points[..., :2] / (SPHERE_SCALE * points[..., 2:3])
