"""Sweeps of simulated trials (``matter-transport experiment``): specs, in-process trials,
results that survive interruption, local and Ray executors. README.md, "Experiments"."""
import os

# numpy's OpenBLAS threads busy-wait on the other core after a BLAS call; a trial never
# needs them, and the jobs of a sweep share the machine. Before any module here imports numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
