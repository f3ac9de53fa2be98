"""The paper's Eq. 20 and Eq. 24 estimators."""

import numpy as np
import pytest
import scipy.optimize
from scipy.special import logsumexp, softmax

from bayes_modirl.errors import InputError
from bayes_modirl.inference.mle import fit_mle
from bayes_modirl.inference.paper_ml import PAPER_LAMBDA2, fit_paper_ml
from tests.inference.synthetic import dataset

ETA = 20.0


def printed_gradient(F, actions, w, eta):
    """The gradient printed after Eq. 18 (of the factorised Eq. 14), one module at a time."""
    T = len(actions)
    grad = np.zeros(F.shape[1])
    for m in range(F.shape[1]):
        p = softmax(eta * w[m] * F[:, m, :], axis=1)
        grad[m] = np.sum(eta * F[np.arange(T), m, actions] - eta * np.sum(F[:, m, :] * p, axis=1))
    return grad


@pytest.fixture(scope="module")
def interior():
    return dataset(31, 600, [0.5, 0.3, 0.2], ETA)


@pytest.fixture(scope="module")
def boundary():
    return dataset(27, 600, [0.7, 0.3, 0.0], ETA)


def test_eq20_joint_recovers_the_constrained_mle_in_the_interior(interior):
    F, actions = interior
    est = fit_paper_ml(F, actions, eta=ETA)
    assert est.method == "paper-ml" and est.converged, est.message
    np.testing.assert_allclose(est.w, fit_mle(F, actions, eta=ETA).w, atol=1e-7)
    assert est.objective < 1e-12 * len(actions) ** 2
    assert est.details["tangent_hessian_max_eigenvalue"] < 0  # a maximum, not a saddle


def test_eq20_factorised_zeroes_the_printed_gradient(interior):
    """With factorised=True the stationarity residual is exactly the printed formula + lambda."""
    F, actions = interior
    est = fit_paper_ml(F, actions, eta=ETA, factorised=True)
    assert est.converged
    np.testing.assert_allclose(
        printed_gradient(F, actions, est.w, ETA) + est.multiplier, 0.0, atol=1e-6 * len(actions)
    )
    np.testing.assert_allclose(est.w.sum(), 1.0, atol=1e-12)


def test_eq20_factorised_is_the_factorised_maximum_on_the_constraint_plane(interior):
    F, actions = interior

    def negative(w):
        z = ETA * w[None, :, None] * F
        per_module = z[np.arange(len(actions)), :, actions] - logsumexp(z, axis=2)
        return -per_module.sum()

    ref = scipy.optimize.minimize(
        negative,
        np.full(3, 1 / 3),
        method="SLSQP",
        constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1}],
        options={"ftol": 1e-15, "maxiter": 500},
    )
    assert ref.success
    np.testing.assert_allclose(
        fit_paper_ml(F, actions, eta=ETA, factorised=True).w, ref.x, atol=1e-5
    )


def test_eq20_may_leave_the_simplex(boundary):
    """The printed equations bound nothing: the zero weight is estimated below zero."""
    F, actions = boundary
    est = fit_paper_ml(F, actions, eta=ETA)
    assert est.converged
    assert est.w[2] < -1e-3
    assert fit_mle(F, actions, eta=ETA).w[2] < 1e-5


def test_eq24_with_the_paper_lambda2_equals_eq20_in_the_interior(interior):
    """On the simplex ||w||_1 is constant: the penalty's gradient is absorbed by lambda_1."""
    F, actions = interior
    ml = fit_paper_ml(F, actions, eta=ETA)
    rml = fit_paper_ml(F, actions, eta=ETA, regularised=True)
    assert rml.method == "paper-rml" and rml.converged
    np.testing.assert_allclose(rml.w, ml.w, atol=1e-9)
    # smallest w is 0.2 here, tanh(100 * 0.2 / 2) = 1 - 4e-9: the multiplier shifts by lambda2
    np.testing.assert_allclose(rml.multiplier - ml.multiplier, PAPER_LAMBDA2, rtol=1e-6)


def test_eq24_penalty_acts_on_weights_near_or_below_zero(boundary):
    F, actions = boundary
    ml = fit_paper_ml(F, actions, eta=ETA)
    strong = fit_paper_ml(F, actions, eta=ETA, regularised=True, lambda2=50.0)
    assert strong.converged
    assert abs(strong.w[2]) < abs(ml.w[2])  # pulled towards zero
    # the paper's lambda2 = 1e-4 moves it by about lambda2 / curvature only
    paper = fit_paper_ml(F, actions, eta=ETA, regularised=True)
    curvature = abs(ml.details["tangent_hessian_max_eigenvalue"])
    # |dw| <= |d penalty gradient| / smallest curvature, and tanh differences are <= 2
    bound = np.sqrt(3) * 2 * PAPER_LAMBDA2 / curvature
    assert 0 < np.linalg.norm(paper.w - ml.w) <= 1.01 * bound


def test_paper_estimators_need_a_fixed_eta(interior):
    F, actions = interior
    with pytest.raises(InputError, match="fixed eta"):
        fit_paper_ml(F, actions, eta=None)
