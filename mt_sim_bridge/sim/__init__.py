"""The simulated robot and its world (no rclpy): rugose terrain, the pybullet world and its
servos, the trial session with its outcomes and figures, the bridge's pacing policy and
physics loop, and calibration."""
