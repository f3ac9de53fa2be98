"""The one L-BFGS helper (inference/optimise.py)."""

import numpy as np
import pytest

from bayes_modirl.errors import FitError
from bayes_modirl.inference.optimise import lbfgs


def test_it_finds_a_quadratics_minimum():
    A = np.array([[3.0, 1.0], [1.0, 2.0]])
    b = np.array([1.0, -2.0])
    res = lbfgs(lambda x: (0.5 * x @ A @ x - b @ x, A @ x - b), np.zeros(2), must_move=True)
    np.testing.assert_allclose(res.x, np.linalg.solve(A, b), atol=1e-5)


def test_a_search_that_cannot_leave_its_start_is_an_error():
    """A gradient that is not finite at the start: SciPy's search stops there, and the
    helper says so instead of returning the start as an estimate."""

    def broken(x):
        return float(np.sum(x**2)), np.full_like(x, np.nan)

    with pytest.raises(FitError, match="did not leave its start"):
        lbfgs(broken, np.ones(3), must_move=True)
    assert np.allclose(lbfgs(broken, np.ones(3)).x, 1.0)  # without the check: the start
