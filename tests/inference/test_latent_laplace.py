"""The Laplace approximation of the sparse likelihood where the maximum-likelihood estimate
has none: the posterior mode in unconstrained coordinates (inference/latent.py)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
import pytest

from bayes_modirl.errors import FitError
from bayes_modirl.inference.latent import (
    SIGMA_PRIOR,
    _log_prior,
    fit_latent_map,
    laplace_draws,
    latent_arrays,
)
from bayes_modirl.inference.model import ACTION_BIAS_SCALE, ETA_PRIOR
from bayes_modirl.workflow.simulate import simulate_study, tracker_recording
from bayes_modirl.workflow.sparse import sparse_trials
from bayes_modirl.world.sparse import WorldCandidates
from bayes_modirl.world.tracker import Tracker


def _reference_log_prior(x, N, A, alpha):
    """The priors' log density pushed to the coordinates (w's log-ratios, log η, log σ,
    the bias's first A − 1), by the change of variables with the Jacobian computed by
    autodiff: Dirichlet(w) |det ∂w₁..w_{N−1}/∂x|, LogNormal(η) η, LogNormal(σ) σ, and the
    zero-sum normal's density of the whole bias."""

    def simplex(v):
        return jax.nn.softmax(jnp.concatenate([v, jnp.zeros(1)]))

    v = x[: N - 1]
    w = simplex(v)
    jac = jax.jacobian(lambda v: simplex(v)[: N - 1])(v)
    lp = dist.Dirichlet(jnp.asarray(alpha)).log_prob(w) + jnp.log(jnp.abs(jnp.linalg.det(jac)))
    eta, sigma = jnp.exp(x[N - 1]), jnp.exp(x[N])
    lp += dist.LogNormal(*ETA_PRIOR).log_prob(eta) + x[N - 1]
    lp += dist.LogNormal(*SIGMA_PRIOR).log_prob(sigma) + x[N]
    free = x[N + 1 :]
    b = jnp.concatenate([free, -free.sum(keepdims=True)])
    lp += dist.Normal(0.0, ACTION_BIAS_SCALE).log_prob(b).sum()
    return lp


@pytest.mark.parametrize("alpha", [(1.0, 1.0, 1.0), (0.5, 2.0, 1.5)])
def test_the_log_prior_is_the_priors_change_of_variables(alpha):
    """Differences of the log prior between random points equal those of the reference
    (a constant apart: the densities' normalisers)."""
    N, A = 3, 5
    rng = np.random.default_rng(0)
    xs = rng.normal(0, 1.5, (6, N + 1 + A - 1)).astype(np.float32)
    a = jnp.asarray(alpha, jnp.float32)
    ours = np.array([float(_log_prior(jnp.asarray(x), N, True, None, a)) for x in xs])
    ref = np.array([float(_reference_log_prior(jnp.asarray(x), N, A, alpha)) for x in xs])
    np.testing.assert_allclose(ours - ours[0], ref - ref[0], atol=2e-3)


@pytest.fixture(scope="module")
def flat_module(qtables):
    """A short 3.3 Hz recording whose first module's unit Q-values are the same for every
    action: its weight only scales the others', so η and that weight trade along a flat
    direction of the likelihood."""
    study = simulate_study([0.3, 0.4, 0.3], 20.0, n_trials=1, n_steps=120, seed=3, qtables=qtables)
    rec = tracker_recording(study, Tracker(rate_hz=3.3), seed=3)
    (trial,) = sparse_trials(rec, study.layout, qtables.config)
    trial = dataclasses.replace(trial, radius=0.14)

    def features(states):
        F = np.asarray(qtables.features(states)).copy()
        F[:, 0, :] = 1.0
        return F

    return latent_arrays([WorldCandidates(qtables.config, qtables).candidates(trial)], features)


def test_no_laplace_at_a_flat_maximum_but_at_the_posterior_mode(flat_module):
    mle = fit_latent_map(flat_module, sigma=0.035)
    with pytest.raises(FitError, match="not positive definite"):
        laplace_draws(flat_module, mle, sigma=0.035)
    mode = fit_latent_map(flat_module, sigma=0.035, start=mle, alpha=np.ones(3))
    draws = laplace_draws(flat_module, mode, sigma=0.035, draws=4000, seed=1)
    w = draws["w"]
    assert np.all(np.isfinite(w)) and np.allclose(w.sum(axis=1), 1.0, atol=1e-5)
    # the mode is inside the simplex, and the draws spread about it
    assert np.all(mode["w"] > 1e-3)
    assert np.all(w.std(axis=0) > 1e-3)
    # the posterior mode's likelihood is at most the maximum's
    assert mode["log_likelihood"] <= mle["log_likelihood"] + 1e-3


@pytest.mark.parametrize(
    ("rows", "high", "low"), [(50_000, 121, 0), (3_000, 4, -2), (10, 10**9, 0), (0, 5, 0)]
)
def test_distinct_rows_is_numpys_unique_of_the_rows(rows, high, low):
    """The mixed-radix grouping gives numpy's ``unique(axis=0, return_inverse=True)``,
    rows and order, for states in a small range (the table of keys), a negative one and
    one too wide for the table (sorted keys)."""
    from bayes_modirl.inference.latent import distinct_rows

    rng = np.random.default_rng(rows)
    a = rng.integers(low, high, size=(rows, 3))
    if rows:
        a = a[rng.integers(0, max(rows // 10, 1), rows)]  # repeated rows
    want, inverse = np.unique(a, axis=0, return_inverse=True)
    got, got_inverse = distinct_rows(a)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_inverse, inverse.ravel())
    assert got.dtype == a.dtype
