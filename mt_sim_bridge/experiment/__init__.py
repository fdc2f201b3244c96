"""Sweeps of simulated trials (``matter-transport experiment``): specs, in-process trials,
results that survive interruption, local and Ray executors. README.md, "Experiments"."""
