"""The simulated robot and its world (no rclpy): rugose terrain, the pybullet world and its
servos, the trial session with its outcomes and figures, calibration and ``bench sim``."""
