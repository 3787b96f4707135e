"""Riemannian Flow Matching Policies for LeRobot.

Importing this package registers the `rfmp` policy type with LeRobot.
"""

from .configuration_rfmp import RFMPConfig

__all__ = ["RFMPConfig"]
