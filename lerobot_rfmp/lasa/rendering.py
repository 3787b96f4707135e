"""Fast numpy/PIL pictures of LASA trajectories: the 48x48 policy observation, RGB cameras at a resolution of the
user's choice (a full view and a moving "wrist" view around the current point), and the scene for `env.render()`.

Both use one fixed camera per dataset, computed from its demonstrations only, so the dataset and the environment
give the identical picture for the same path:

- R^2: the square that holds the demonstrations' bounding box (centred, plus a margin), x to the right, y up.
- S^2: an orthographic view of the unit sphere from the direction of the demonstrations' centroid, so the data lies
  on the visible hemisphere; the screen's "up" is the plane's y axis tilted into the view. Parts of a path on the
  far hemisphere are hidden.

Lines are drawn at a multiple of the output size and box-filtered down, which antialiases them.
"""

import functools

import numpy as np
from PIL import Image, ImageDraw

OBSERVATION_SIZE = 48
SCENE_SIZE = 384

_MARGIN = 0.08  # empty border around the demonstrations, as a fraction of their half-extent
_SPHERE_FILL = 0.94  # radius of the sphere's disc, as a fraction of half the picture
_LIGHT = np.array([-0.4, 0.5, 0.77]) / np.linalg.norm([-0.4, 0.5, 0.77])  # from the upper left, in view coordinates

# Observation: 4x supersampling, a 2 px black line on white (plane) or on a grey shaded sphere.
_OBS_SUPERSAMPLING = 4
_OBS_LINE_WIDTH = 2
_INK = 0
_PAPER = 255

# Scene: 2x supersampling, RGB.
_SCENE_SUPERSAMPLING = 2
_DEMO_COLOUR = (150, 150, 150)
_ROLLOUT_COLOUR = (31, 119, 180)
_CURRENT_COLOUR = (214, 39, 40)
_GOAL_COLOUR = (40, 40, 40)


# Cameras: "full" sees the whole drawing as the 48x48 observation does, "wrist" WRIST_ZOOM times closer, centred on
# the current point (as a camera on the pen would); both in RGB, the path in ink with the current point marked.
CAMERAS = ("full", "wrist")
WRIST_ZOOM = 3.0
_CAMERA_SUPERSAMPLING = 2
_CAMERA_INK = (20, 40, 120)
_CAMERA_MARKER = (214, 39, 40)
# The plane is graph paper: a fixed grid gives the cameras what a robot's camera gets from the scene around the task,
# a reference for the absolute position that a crop or a close view does not remove (the sphere has its shading).
_GRID_SPACING = 0.25  # in normalized screen coordinates, [-1, 1] across the full view
_GRID_COLOUR = (205, 215, 225)


def check_camera_names(cameras: tuple[str, ...] | list[str], image_size: int) -> None:
    """Raise ValueError for unknown or repeated camera names, or an `image_size` that is not a whole number >= 8."""
    if isinstance(image_size, bool) or not isinstance(image_size, int) or image_size < 8:
        raise ValueError(f"`image_size` must be an integer of at least 8 pixels. Got {image_size!r}.")
    unknown = [name for name in cameras if name not in CAMERAS]
    if not cameras or unknown or len(set(cameras)) != len(cameras):
        raise ValueError(f"`cameras` must name distinct cameras among {CAMERAS}. Got {list(cameras)}.")


def _screen_coordinates(points: np.ndarray, variant: str, demos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalized screen coordinates (n, 2) in [-1, 1] (y up) of points (n, D), and whether each one is visible."""
    if variant == "euclidean":
        low, high = demos.reshape(-1, 2).min(axis=0), demos.reshape(-1, 2).max(axis=0)
        half_extent = (high - low).max() / 2 * (1 + _MARGIN)
        return (points - (low + high) / 2) / half_extent, np.ones(len(points), dtype=bool)
    if variant == "sphere":
        forward = demos.reshape(-1, 3).mean(axis=0)
        forward /= np.linalg.norm(forward)
        # The demonstrations are centred near the north pole, so the plane's y axis is never parallel to the view.
        up = np.array([0.0, 1.0, 0.0]) - forward[1] * forward
        up /= np.linalg.norm(up)
        right = np.cross(up, forward)
        return _SPHERE_FILL * points @ np.stack([right, up], axis=1), points @ forward > 0
    raise ValueError(f"Unknown variant {variant!r}. Valid names: euclidean, sphere.")


def _pixels(points: np.ndarray, variant: str, demos: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (n, 2) of points (n, D) in a (size, size) picture, and whether each one is visible."""
    screen, visible = _screen_coordinates(points, variant, demos)
    return np.stack([(screen[:, 0] + 1) / 2 * size, (1 - screen[:, 1]) / 2 * size], axis=1), visible


def _visible_polylines(points: np.ndarray, variant: str, demos: np.ndarray, size: int) -> list[list[float]]:
    """The runs of two or more consecutive visible points of a path, as flat pixel lists for `ImageDraw.line`."""
    pixels, visible = _pixels(points, variant, demos, size)
    breaks = np.flatnonzero(np.diff(visible.astype(np.int8))) + 1
    runs = zip(np.split(pixels, breaks), np.split(visible, breaks))
    return [run.ravel().tolist() for run, shown in runs if len(run) > 1 and shown[0]]


@functools.lru_cache(maxsize=4)
def _sphere_shading(size: int) -> np.ndarray:
    """A (size, size) uint8 Lambert-shaded grey sphere on white, lit from the upper left. Read-only."""
    shading = _shaded_sphere(size, np.zeros(2), 1.0)
    shading.flags.writeable = False
    return shading


def _shaded_sphere(size: int, centre: np.ndarray, zoom: float) -> np.ndarray:
    """The shaded sphere of `_sphere_shading` seen `zoom` times closer around the screen point `centre` (x, y)."""
    centres = (np.arange(size) + 0.5) / size * 2 - 1
    x, y = np.meshgrid((centre[0] + centres / zoom) / _SPHERE_FILL, (centre[1] - centres / zoom) / _SPHERE_FILL)
    squared_radius = x**2 + y**2
    inside = squared_radius < 1
    normal_z = np.sqrt(np.clip(1 - squared_radius, 0, None))
    lambert = np.clip(x * _LIGHT[0] + y * _LIGHT[1] + normal_z * _LIGHT[2], 0, None)
    return np.where(inside, 110 + 120 * lambert, _PAPER).astype(np.uint8)


def _canvas(variant: str, size: int, mode: str) -> Image.Image:
    if variant == "sphere":
        return Image.fromarray(_sphere_shading(size)).convert(mode)
    return Image.new(mode, (size, size), _PAPER if mode == "L" else (_PAPER,) * 3)


def render_observation_image(path: np.ndarray, variant: str, demos: np.ndarray) -> np.ndarray:
    """The policy's picture of the drawing so far: a 48x48 grayscale image as (48, 48, 3) uint8, channels equal.

    Args:
        path: (k, D) positions visited so far, the current one included. With fewer than two points nothing is drawn
            yet: the picture is blank on R^2 and an empty shaded sphere on S^2.
        variant: "euclidean" (D = 2) or "sphere" (D = 3).
        demos: (n_demos, T, D) demonstrations of the dataset; they fix the camera and are not drawn.
    """
    size = OBSERVATION_SIZE * _OBS_SUPERSAMPLING
    canvas = _canvas(variant, size, "L")
    draw = ImageDraw.Draw(canvas)
    for line in _visible_polylines(np.asarray(path, dtype=np.float64), variant, demos, size):
        draw.line(line, fill=_INK, width=_OBS_LINE_WIDTH * _OBS_SUPERSAMPLING)
    gray = np.asarray(canvas.resize((OBSERVATION_SIZE, OBSERVATION_SIZE), Image.Resampling.BOX))
    return np.repeat(gray[:, :, None], 3, axis=2)


def render_camera(path: np.ndarray, variant: str, demos: np.ndarray, camera: str, size: int) -> np.ndarray:
    """A (size, size, 3) uint8 RGB camera picture of the drawing so far: the path in ink, the current point marked,
    on graph paper (the plane) or on the shaded sphere.

    Args:
        path: (k, D) positions visited so far, k >= 1, the current one last.
        variant: "euclidean" (D = 2) or "sphere" (D = 3).
        demos: (n_demos, T, D) demonstrations of the dataset; they fix the cameras and are not drawn.
        camera: "full" (the whole drawing, as `render_observation_image` frames it) or "wrist" (`WRIST_ZOOM` times
            closer, centred on the current point).
        size: Side of the picture in pixels.
    """
    if camera not in CAMERAS:
        raise ValueError(f"Unknown camera {camera!r}. Valid names: {', '.join(CAMERAS)}.")
    path = np.asarray(path, dtype=np.float64)
    screen, visible = _screen_coordinates(path, variant, demos)
    centre, zoom = (screen[-1], WRIST_ZOOM) if camera == "wrist" else (np.zeros(2), 1.0)
    scale = size * _CAMERA_SUPERSAMPLING
    pixels = np.stack(
        [((screen[:, 0] - centre[0]) * zoom + 1) / 2 * scale, (1 - (screen[:, 1] - centre[1]) * zoom) / 2 * scale],
        axis=1,
    )
    # The line keeps the observation's width relative to the picture: 2 pixels in 48.
    width = max(1, round(_OBS_LINE_WIDTH * scale / OBSERVATION_SIZE))
    if variant == "sphere":
        canvas = Image.fromarray(_shaded_sphere(scale, centre, zoom)).convert("RGB")
        draw = ImageDraw.Draw(canvas)
    else:
        canvas = Image.new("RGB", (scale, scale), (_PAPER,) * 3)
        draw = ImageDraw.Draw(canvas)
        ticks = np.arange(-1.0, 1.0 + 1e-9, _GRID_SPACING)
        for x in ((ticks - centre[0]) * zoom + 1) / 2 * scale:
            draw.line((x, 0, x, scale), fill=_GRID_COLOUR, width=max(1, width // 2))
        for y in (1 - (ticks - centre[1]) * zoom) / 2 * scale:
            draw.line((0, y, scale, y), fill=_GRID_COLOUR, width=max(1, width // 2))
    breaks = np.flatnonzero(np.diff(visible.astype(np.int8))) + 1
    for run, shown in zip(np.split(pixels, breaks), np.split(visible, breaks)):
        if len(run) > 1 and shown[0]:
            draw.line(run.ravel().tolist(), fill=_CAMERA_INK, width=width, joint="curve")
    if visible[-1]:
        (x, y), radius = pixels[-1], 1.5 * width
        draw.ellipse((x - radius, y - radius, x + radius, y + radius), fill=_CAMERA_MARKER)
    return np.asarray(canvas.resize((size, size), Image.Resampling.BOX))


def render_scene(
    path: np.ndarray, variant: str, demos: np.ndarray, goal: np.ndarray, size: int = SCENE_SIZE
) -> np.ndarray:
    """A (size, size, 3) uint8 picture for videos: the demonstrations in thin grey, the path so far as a blue line,
    its current (last) point as a red dot and the goal as a dark ring, in the same camera as the observation.

    Args:
        path: (k, D) positions visited so far, k >= 1.
        variant: "euclidean" (D = 2) or "sphere" (D = 3).
        demos: (n_demos, T, D) demonstrations of the dataset.
        goal: (D,) shared end point of the demonstrations.
        size: Side of the picture in pixels.
    """
    scale = _SCENE_SUPERSAMPLING
    canvas = _canvas(variant, size * scale, "RGB")
    draw = ImageDraw.Draw(canvas)
    for demo in demos:
        for line in _visible_polylines(demo, variant, demos, size * scale):
            draw.line(line, fill=_DEMO_COLOUR, width=scale)
    path = np.asarray(path, dtype=np.float64)
    for line in _visible_polylines(path, variant, demos, size * scale):
        draw.line(line, fill=_ROLLOUT_COLOUR, width=3 * scale, joint="curve")
    radius = 5 * scale
    markers = np.stack([goal, path[-1]])
    for (x, y), visible, fill, outline in zip(
        *_pixels(markers, variant, demos, size * scale), (None, _CURRENT_COLOUR), (_GOAL_COLOUR, None)
    ):
        if visible:
            draw.ellipse((x - radius, y - radius, x + radius, y + radius), fill=fill, outline=outline, width=scale)
    return np.asarray(canvas.resize((size, size), Image.Resampling.BOX))
