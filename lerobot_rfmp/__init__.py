"""Riemannian Flow Matching Policies for LeRobot.

Importing this package registers the `rfmp` policy type with LeRobot, with its processor steps, the `lasa` and
`metaworld_state` environments and the simulated `lasa_sim` robot.
"""

from lerobot_rfmp import (
    envs,  # noqa: F401  (registers the LASA and MetaWorld environments)
    robots,  # noqa: F401  (registers the simulated LASA robot)
)
from lerobot_rfmp.policy import RFMPConfig, RFMPPolicy, make_rfmp_pre_post_processors

__all__ = ["RFMPConfig", "RFMPPolicy", "make_rfmp_pre_post_processors"]
