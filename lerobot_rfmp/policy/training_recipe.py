"""RFMP's default training recipe, chosen from the policy's inputs.

A state-based policy trains on long windows of consecutive frames: many references per loaded window, each with a
few draws. A visuomotor policy pays a decoded and encoded image per observation and camera, so its windows hold a
few observations `observation_stride` frames apart, each reference gets many draws, and the frames are resized and
cropped to a working resolution first. The fields a user sets are kept; the recipe fills only those left at None.

Within `lerobot-train` the training window is needed (LeRobot's dataset factory reads
`RFMPConfig.observation_delta_indices`) before the policy's features are set: the features then come from the
dataset that the command line names (`--dataset.repo_id`, `--dataset.root`, or the file of `--config_path`), read
from its local `meta/info.json`, as LeRobot's own config recovers its command-line paths (`lerobot.configs.parser`).
"""

import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from lerobot.configs import FeatureType
from lerobot.utils.constants import HF_LEROBOT_HOME
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_rfmp.policy.validation import lerobot_cli_setting

_LOGGER = logging.getLogger(__name__)
TRAIN_PROGRAMS = ("lerobot-train", "lerobot_train")  # its console script, and its module under `accelerate launch`

# The fields a recipe chooses (None in a config: not set by the user).
WINDOW_FIELDS = ("references_per_sample", "samples_per_reference", "observation_stride")
IMAGE_FIELDS = ("image_encoder_stages", "resize_shape", "crop_ratio", "image_encoder_dtype")

STATE_RECIPE = {"references_per_sample": 150, "samples_per_reference": 3, "observation_stride": 1}
"""Consecutive references, so that one loaded window yields many chunks (a window of states costs little)."""

# Visuomotor: the images are resized so that their shorter side is at most this many pixels, then cropped to
# CROP_RATIO of it (randomly in training, at the centre at inference, as Diffusion Policy does).
WORKING_SHORT_SIDE = 64
CROP_RATIO = 0.9
# Cropped pixels encoded per training window, all cameras together: nine 57x57 crops of two cameras. The encoder's
# cost grows with the pixels, so the frames per window shrink with more cameras and larger images.
WINDOW_PIXEL_BUDGET = 9 * 2 * 57 * 57
FRAMES_PER_WINDOW = (6, 40)  # the fewest and the most observations per window per camera
CONTEXT_FRAMES = 5  # context observations behind the first reference: `context_window` / `observation_stride`
MIN_REFERENCES = 2
DRAWS_PER_REFERENCE = 12  # few references per window, so each gets many (flow time, base sample, context) draws
ENCODER_STAGES = 2  # ResNet-18 cut after stage 2: an 8x8 map on 57x57 crops, a fraction of the full trunk's cost
ENCODER_DTYPE = "auto"  # bfloat16 where the device computes it (`vision.encoder_autocast_dtype`)


@dataclass(frozen=True)
class Recipe:
    """The values a recipe gives the unset fields, and why (for the training log and the model card)."""

    name: str
    values: dict
    reason: str


def choose_recipe(image_shapes: Mapping[str, tuple[int, ...]], context_window: int) -> Recipe:
    """The recipe for a policy with these image features ({key: (3, H, W)}; none: state-based)."""
    if not image_shapes:
        return Recipe("state", dict(STATE_RECIPE), "no image among the inputs")
    cameras = len(image_shapes)
    _, height, width = next(iter(image_shapes.values()))
    scale = min(1.0, WORKING_SHORT_SIDE / min(height, width))
    resize = (max(1, round(height * scale)), max(1, round(width * scale)))
    crop = (int(resize[0] * CROP_RATIO), int(resize[1] * CROP_RATIO))
    low, high = FRAMES_PER_WINDOW
    frames = min(high, max(low, WINDOW_PIXEL_BUDGET // (cameras * crop[0] * crop[1])))
    # The smallest stride (a divisor of the context window, so that the gaps lie on its grid) that keeps at most
    # CONTEXT_FRAMES context observations.
    stride = next(
        s for s in range(1, context_window + 1) if context_window % s == 0 and context_window // s <= CONTEXT_FRAMES
    )
    values = {
        "references_per_sample": max(MIN_REFERENCES, frames - context_window // stride),
        "samples_per_reference": DRAWS_PER_REFERENCE,
        "observation_stride": stride,
        "image_encoder_stages": ENCODER_STAGES,
        "resize_shape": resize,
        "crop_ratio": CROP_RATIO,
        "image_encoder_dtype": ENCODER_DTYPE,
    }
    reason = (
        f"{cameras} camera{'s' if cameras > 1 else ''} at {height}x{width}: frames resized to {resize[0]}x{resize[1]}"
        f" and cropped to {crop[0]}x{crop[1]}, {values['references_per_sample'] + context_window // stride} "
        f"observations {stride} frames apart per training window"
    )
    return Recipe("visuomotor", values, reason)


def command_line_image_shapes() -> dict[str, tuple[int, ...]] | None:
    """The (3, H, W) shapes of the camera features of the dataset `lerobot-train` trains on (`--dataset.repo_id`,
    `--dataset.root`, from the command line or the `--config_path` file), from its local metadata; None in other
    programs, where no dataset is named, or where its metadata is not on this machine (nothing is downloaded)."""
    repo_id, root = (lerobot_cli_setting(TRAIN_PROGRAMS, f"dataset.{name}") for name in ("repo_id", "root"))
    if root is None and repo_id:
        root = HF_LEROBOT_HOME / repo_id
    info = Path(root) / "meta" / "info.json" if root else None
    if info is None or not info.is_file():
        return None
    try:
        features = dataset_to_policy_features(json.loads(info.read_text())["features"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return {key: tuple(f.shape) for key, f in features.items() if f.type is FeatureType.VISUAL}
