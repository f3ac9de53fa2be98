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


def test_a_start_already_at_the_optimum_within_precision_is_an_estimate():
    """A warm start at the minimum of a steep float32 objective: the gradient there is
    not small (rounding), but no step lowers the value at its precision; SciPy calls it
    converged and the helper returns the start instead of calling the search stuck. A
    line search that fails there is still an error."""
    scale = np.float32(1e6)
    x0 = np.array([1e-7, 0.0])

    def steep(x):
        v = np.float32(300.0) + scale * np.float32(x[0]) ** 2 + np.float32(x[1]) ** 2
        return float(v), np.array([2 * scale * x[0], 2 * x[1]])

    res = lbfgs(steep, x0, must_move=True)
    assert res.status == 0 and np.max(np.abs(res.jac)) > 1e-3
    np.testing.assert_allclose(res.x, x0, atol=1e-9)

    def wrong_gradient(x):  # a gradient no step along it can follow: the search fails
        return float(np.sum(x**2)), np.array([-1.0, -1.0])

    with pytest.raises(FitError, match="did not leave its start"):
        lbfgs(wrong_gradient, np.zeros(2), must_move=True)
