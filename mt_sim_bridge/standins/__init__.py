"""What stands in for the hardware: the bridge node (the whole robot, on the simulated
world), the actuator emulator (MIT-mode actuators on a CAN bus) and the plants behind it,
and ``bench can`` (the CAN driver against emulated actuators)."""
