"""The constrained MLE against independent optimisers: statsmodels and SciPy's SLSQP."""

import numpy as np
import pytest
import scipy.optimize
from scipy.special import logsumexp
from statsmodels.discrete.conditional_models import ConditionalLogit

from bayes_modirl.errors import InputError
from bayes_modirl.inference.mle import fit_mle
from tests.inference.synthetic import dataset


def np_log_lik(F, actions, beta):
    logits = np.einsum("tna,n->ta", F, beta)
    return np.sum(logits[np.arange(len(actions)), actions] - logsumexp(logits, axis=1))


def conditional_logit(F, actions):
    """statsmodels' conditional logit: one group per step, one row per (step, action)."""
    T, N, A = F.shape
    endog = (np.arange(A)[None, :] == actions[:, None]).astype(float).ravel()
    exog = F.transpose(0, 2, 1).reshape(T * A, N)
    model = ConditionalLogit(endog, exog, groups=np.repeat(np.arange(T), A))
    result = model.fit(method="newton", maxiter=200, tol=1e-12, disp=False)
    assert np.max(np.abs(model.score(result.params))) < 1e-6  # converged: the score vanishes
    return result


def slsqp_on_simplex(F, actions, eta, alpha=1.0, lower=0.0):
    """Maximise the log posterior over w with explicit bounds and the equality constraint."""
    n = F.shape[1]

    def negative(w):
        prior = np.sum((np.asarray(alpha) - 1) * np.log(np.maximum(w, 1e-300)))
        return -(np_log_lik(F, actions, eta * w) + prior)

    res = scipy.optimize.minimize(
        negative,
        np.full(n, 1 / n),
        method="SLSQP",
        bounds=[(lower, 1)] * n,
        constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1}],
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    assert res.success, res.message
    return res.x


@pytest.fixture(scope="module")
def interior():
    return dataset(21, 600, [0.5, 0.3, 0.2], 15.0)


def test_eta_free_beta_equals_statsmodels_conditional_logit(interior):
    F, actions = interior
    est = fit_mle(F, actions)
    ref = conditional_logit(F, actions)
    assert est.converged
    np.testing.assert_allclose(est.beta, ref.params, rtol=1e-4)
    np.testing.assert_allclose(est.eta, ref.params.sum(), rtol=1e-4)
    np.testing.assert_allclose(est.w, ref.params / ref.params.sum(), rtol=1e-4)
    np.testing.assert_allclose(est.log_likelihood, ref.llf, rtol=1e-9)


def test_eta_free_standard_errors_are_the_delta_method_of_statsmodels(interior):
    F, actions = interior
    est = fit_mle(F, actions)
    cov = conditional_logit(F, actions).cov_params()
    eta = est.beta.sum()
    jac = (np.eye(3) - np.outer(est.beta / eta, np.ones(3))) / eta
    np.testing.assert_allclose(est.w_sd, np.sqrt(np.diag(jac @ cov @ jac.T)), rtol=1e-3)
    np.testing.assert_allclose(est.eta_sd, np.sqrt(cov.sum()), rtol=1e-3)


@pytest.mark.parametrize("w_true", [(0.5, 0.3, 0.2), (0.7, 0.3, 0.0), (0.0, 0.2, 0.8)])
def test_eta_fixed_equals_slsqp_including_the_boundary(w_true):
    F, actions = dataset(22, 600, w_true, 20.0)
    est = fit_mle(F, actions, eta=20.0)
    ref = slsqp_on_simplex(F, actions, 20.0)
    assert est.converged, est.message
    np.testing.assert_allclose(est.w, ref, atol=1e-5)
    np.testing.assert_allclose(est.w.sum(), 1.0, rtol=1e-12)
    assert np.all(est.w > 0)
    np.testing.assert_allclose(est.beta, 20.0 * est.w)
    assert est.eta == 20.0 and not est.eta_free and est.eta_sd is None


def test_boundary_estimate_sits_on_the_face_when_the_unconstrained_optimum_is_outside():
    F, actions = dataset(27, 600, (0.7, 0.3, 0.0), 20.0)
    unconstrained = slsqp_on_simplex(F, actions, 20.0, lower=-1.0)
    assert unconstrained.min() < -1e-3  # the constraint binds for these data
    est = fit_mle(F, actions, eta=20.0)
    assert est.w[np.argmin(unconstrained)] < 1e-5
    assert est.converged


def test_map_with_alpha_above_one_equals_slsqp():
    F, actions = dataset(24, 600, (0.6, 0.4, 0.0), 10.0)
    alpha = np.array([2.0, 3.0, 1.5])
    est = fit_mle(F, actions, eta=10.0, alpha=alpha)
    assert est.method == "map" and est.converged
    np.testing.assert_allclose(est.w, slsqp_on_simplex(F, actions, 10.0, alpha), atol=1e-5)


def test_standard_errors_match_the_curvature_on_the_simplex(interior):
    """For eta fixed, sd comes from the Hessian restricted to sum(w) = 1 (finite differences)."""
    F, actions = interior
    est = fit_mle(F, actions, eta=15.0)
    # Hessian of the log-likelihood along w(v) = (v1, v2, 1 - v1 - v2), by finite differences
    h = 1e-4

    def f(v):
        return np_log_lik(F, actions, 15.0 * np.array([v[0], v[1], 1 - v[0] - v[1]]))

    v0 = est.w[:2]
    hess = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            ei, ej = np.eye(2)[i] * h, np.eye(2)[j] * h
            hess[i, j] = (f(v0 + ei + ej) - f(v0 + ei - ej) - f(v0 - ei + ej) + f(v0 - ei - ej)) / (
                4 * h * h
            )
    cov = np.linalg.inv(-hess)
    sd = np.sqrt([cov[0, 0], cov[1, 1], cov.sum()])
    np.testing.assert_allclose(est.w_sd, sd, rtol=1e-3)


def test_alpha_below_one_has_no_mode():
    F, actions = dataset(25, 50, (0.5, 0.3, 0.2), 10.0)
    with pytest.raises(InputError, match="alpha >= 1"):
        fit_mle(F, actions, alpha=0.5)
