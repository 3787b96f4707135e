"""The LASA handwriting demonstrations: loading, projection on S^2 and rendering."""

from lerobot_rfmp.lasa.data import (
    AVAILABLE_SHAPES,
    LASA_SHAPES,
    MANIFOLDS,
    MULTI_L,
    LasaDemonstrations,
    load_demonstrations,
)
from lerobot_rfmp.lasa.rendering import render_observation_image, render_scene
from lerobot_rfmp.lasa.sphere_projection import (
    SPHERE_SCALE,
    project_to_sphere,
    projection_centre,
    unproject_from_sphere,
)

__all__ = [
    "AVAILABLE_SHAPES",
    "LASA_SHAPES",
    "MANIFOLDS",
    "MULTI_L",
    "SPHERE_SCALE",
    "LasaDemonstrations",
    "load_demonstrations",
    "project_to_sphere",
    "projection_centre",
    "render_observation_image",
    "render_scene",
    "unproject_from_sphere",
]
