"""The servo law's small linear algebra, the same bits on every CPU (numpy only, no BLAS).

numpy's ``@`` and ``numpy.linalg`` call OpenBLAS, which picks its kernels for the CPU it
runs on, and kernels add in different orders: the servo-mode world of an N = 3 robot
walking 6 s on R_g = 0.17 ended 0.356, 0.398 and 0.445 m from its start with OpenBLAS's
Haswell (also AMD Zen's), SkylakeX and Sandybridge kernels on one machine
(``OPENBLAS_CORETYPE``), because contact on blocks turns last-bit differences into
different steps. A simulation that a Ray cluster of mixed machines, a CI runner and a
user's laptop must agree on cannot depend on that.

Here every product is an elementwise multiplication and every sum a numpy reduction,
whose order of operations is fixed by numpy's own C code, not by the CPU: the results are
the same bits wherever the same numpy runs. The matrices are small (at most 52 rows, for
N = 8's mass matrix) and inverted rarely (every 0.2 s of sim time), so the cost is small
beside a physics step: on this 2-core VM a 52-row inverse takes 0.31 ms against LAPACK's
0.03, a 30-row matrix-vector product 2.2 against 0.7 us, which adds about 16 us to each
step of an N = 8 servo world (two products a step; three inverses and a product every 48
steps).
"""
from __future__ import annotations

import numpy as np


def matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """``matrix @ vector``, each row's sum in numpy's fixed order."""
    return (matrix * vector).sum(axis=1)


def matmul(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``left @ right`` of two matrices, summed term by term in the order of the inner
    index (a reduction over a middle axis adds whole slices one after the other)."""
    return (left[:, :, None] * right[None, :, :]).sum(axis=1)


def inverse(matrix: np.ndarray) -> np.ndarray:
    """The inverse of a square matrix by Gauss-Jordan elimination with partial pivoting.

    Raises :class:`numpy.linalg.LinAlgError` for a singular matrix, as ``numpy.linalg.inv``
    does."""
    matrix = np.asarray(matrix, dtype=float)
    n = len(matrix)
    if matrix.shape != (n, n):
        raise ValueError(f"expected a square matrix, got shape {matrix.shape}")
    work = np.hstack([matrix, np.eye(n)])
    for column in range(n):
        pivot = column + int(np.argmax(np.abs(work[column:, column])))
        if work[pivot, column] == 0.0:
            raise np.linalg.LinAlgError("singular matrix")
        if pivot != column:
            work[[column, pivot]] = work[[pivot, column]]
        work[column] /= work[column, column]
        factors = work[:, column].copy()
        factors[column] = 0.0
        work -= np.multiply.outer(factors, work[column])
    return work[:, n:]
