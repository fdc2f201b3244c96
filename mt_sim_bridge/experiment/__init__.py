"""Sweeps of simulated trials (``matter-transport experiment``): specs, in-process trials,
results that survive interruption, local and Ray executors. README.md, "Experiments".
(numpy's OpenBLAS threads are limited to one for every job by ``mt_sim_bridge``.)"""
