"""What stands in for the hardware: the bridge node (the whole robot, on the simulated
world), the actuator emulator (MIT-mode actuators on a CAN bus) and the plants behind it,
and the benches that run against them: ``bench sim`` (the bridge node beside raw stepping)
and ``bench can`` (the CAN driver against emulated actuators)."""
