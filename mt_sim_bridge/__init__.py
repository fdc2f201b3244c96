"""matter_transport simulation, the top of the stack: the pybullet world and its terrain
(``sim``), what stands in for the hardware (``standins``: the bridge node, the actuator
emulator) and the experiments run on them (``experiment``)."""
import os

# numpy's OpenBLAS threads busy-wait on the other core after a BLAS call; the simulation
# never needs them, and the bridge, the other nodes of the stack and the jobs of a sweep
# share the machine. Set here, before any module of the package imports numpy: Python runs
# this file before any submodule, so no module repeats it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
