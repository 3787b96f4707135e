"""Conversion of the LASA demonstrations to LeRobot datasets."""
