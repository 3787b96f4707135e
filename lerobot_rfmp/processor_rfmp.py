"""Pre- and post-processors of RFMP: LeRobot's default pipelines with RFMP's normalization mapping.

Euclidean features are min-max normalized to [-1, 1]; sphere features pass through unchanged (see RFMPConfig).
"""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_rfmp import RFMPConfig


def make_rfmp_pre_post_processors(
    config: RFMPConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> add batch dim -> device -> normalize; post: unnormalize -> cpu."""
    return make_default_pre_post_processors(config, dataset_stats)
