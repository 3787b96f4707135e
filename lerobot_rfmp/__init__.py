"""Riemannian Flow Matching Policies for LeRobot.

Importing this package registers the `rfmp` policy type with LeRobot.
"""

from . import envs  # noqa: F401  (registers the LASA environment)
from .configuration_rfmp import RFMPConfig

__all__ = ["RFMPConfig"]
