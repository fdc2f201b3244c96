"""matter_transport simulation, the top of the stack: the pybullet world and its terrain
(``sim``), what stands in for the hardware (``standins``: the bridge node, the actuator
emulator) and the experiments run on them (``experiment``)."""
