"""Entry point LeRobot imports by distribution name; importing it registers RFMP and the LASA env."""

import lerobot_rfmp  # noqa: F401
