"""The servo's BLAS-free linear algebra agrees with numpy's to rounding."""
import numpy as np
import pytest

from mt_sim_bridge.sim.linalg import inverse, matmul, matvec


def mass_like(n, seed):
    """A symmetric positive definite matrix with entries from 1e-4 to 1, as a robot's
    joint-space mass matrix has (legs' hip inertias beside the base's mass)."""
    rng = np.random.default_rng(seed)
    factor = rng.standard_normal((n, n)) * np.geomspace(1e-2, 1.0, n)
    return factor @ factor.T + np.diag(np.geomspace(1e-4, 1.0, n))


@pytest.mark.parametrize("n", [1, 2, 10, 52])
def test_products_match_numpys(n):
    rng = np.random.default_rng(n)
    a, b, v = rng.standard_normal((n, n)), rng.standard_normal((n, n)), rng.standard_normal(n)
    np.testing.assert_allclose(matvec(a, v), a @ v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(matmul(a, b), a @ b, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n, seed", [(1, 0), (10, 1), (36, 2), (52, 3)])
def test_the_inverse_of_a_mass_matrix_matches_lapacks(n, seed):
    matrix = mass_like(n, seed)
    mine = inverse(matrix)
    np.testing.assert_allclose(mine, np.linalg.inv(matrix), rtol=1e-8,
                               atol=1e-10 * np.abs(mine).max())
    np.testing.assert_allclose(matmul(matrix, mine), np.eye(n), atol=1e-9)


def test_the_inverse_pivots_past_a_zero_on_the_diagonal():
    matrix = np.array([[0.0, 2.0], [4.0, 1.0]])
    np.testing.assert_allclose(inverse(matrix), np.linalg.inv(matrix), rtol=1e-15)


def test_a_singular_or_non_square_matrix_is_refused():
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        inverse(np.array([[1.0, 2.0], [2.0, 4.0]]))
    with pytest.raises(ValueError, match=r"square matrix, got shape \(2, 3\)"):
        inverse(np.zeros((2, 3)))


def test_the_inputs_are_left_as_they_were():
    matrix = mass_like(5, 7)
    kept = matrix.copy()
    inverse(matrix)
    assert np.array_equal(matrix, kept)
