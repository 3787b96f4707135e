"""Riemannian Flow Matching Policies for LeRobot."""
