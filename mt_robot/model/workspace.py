"""Scratch arrays reused from one block of trials to the next.

The Monte Carlo runs block after block of the same shape. Allocating its half-megabyte
temporaries afresh for every block makes the C library hand the memory back to the system
and fault it in again each time, which costs about as much as the arithmetic; a workspace
keeps one array per name instead. A workspace belongs to one thread.
"""
from __future__ import annotations

import numpy as np


class Workspace:
    """Named arrays, reallocated only when the requested shape or dtype changes."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
        """The array called ``name`` with this shape and dtype (contents undefined)."""
        array = self._arrays.get(name)
        if array is None or array.shape != tuple(shape) or array.dtype != np.dtype(dtype):
            array = self._arrays[name] = np.empty(shape, dtype)
        return array
