"""Helpers every layer uses and that know nothing of the robot: command-line argument types."""
