"""The LASA handwriting demonstrations: loading, projection on S^2, orientations and poses, and rendering."""

from lerobot_rfmp.lasa.data import (
    ALL_VARIANTS,
    AVAILABLE_SHAPES,
    LASA_SHAPES,
    MULTI_L,
    VARIANT_SPECS,
    VARIANTS,
    LasaDemonstrations,
    load_demonstrations,
)
from lerobot_rfmp.lasa.poses import POSE_SPEC, POSE_VARIANTS
from lerobot_rfmp.lasa.rendering import render_observation_image, render_scene
from lerobot_rfmp.lasa.sphere_projection import (
    SPHERE_SCALE,
    project_to_sphere,
    projection_centre,
    unproject_from_sphere,
)

__all__ = [
    "ALL_VARIANTS",
    "AVAILABLE_SHAPES",
    "LASA_SHAPES",
    "MULTI_L",
    "POSE_SPEC",
    "POSE_VARIANTS",
    "SPHERE_SCALE",
    "VARIANTS",
    "VARIANT_SPECS",
    "LasaDemonstrations",
    "load_demonstrations",
    "project_to_sphere",
    "projection_centre",
    "render_observation_image",
    "render_scene",
    "unproject_from_sphere",
]
