"""The LASA handwriting demonstrations: loading, projection on S^2, orientations and poses, and rendering."""

from lerobot_rfmp.lasa.data import (
    ALL_MANIFOLDS,
    AVAILABLE_SHAPES,
    LASA_SHAPES,
    MANIFOLD_SPECS,
    MANIFOLDS,
    MULTI_L,
    LasaDemonstrations,
    load_demonstrations,
)
from lerobot_rfmp.lasa.poses import POSE_MANIFOLDS, POSE_SPEC
from lerobot_rfmp.lasa.rendering import render_observation_image, render_scene
from lerobot_rfmp.lasa.sphere_projection import (
    SPHERE_SCALE,
    project_to_sphere,
    projection_centre,
    unproject_from_sphere,
)

__all__ = [
    "ALL_MANIFOLDS",
    "AVAILABLE_SHAPES",
    "LASA_SHAPES",
    "MANIFOLDS",
    "MANIFOLD_SPECS",
    "MULTI_L",
    "POSE_MANIFOLDS",
    "POSE_SPEC",
    "SPHERE_SCALE",
    "LasaDemonstrations",
    "load_demonstrations",
    "project_to_sphere",
    "projection_centre",
    "render_observation_image",
    "render_scene",
    "unproject_from_sphere",
]
