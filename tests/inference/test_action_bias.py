"""Intrinsic action preferences: a zero-sum bias per action in the logits.

The recovery data imitate a walker who follows a path: the walkway module mostly prefers
going straight on, and the walker goes straight on 1.5 nats more readily than the modules
say. Without the bias the straight-ahead preference is credited to the walkway module.
"""

import numpy as np
import pytest
import scipy.optimize
from numpyro.infer.util import log_density

from bayes_modirl.errors import InputError
from bayes_modirl.inference import (
    counts_log_likelihood,
    fit_arrays,
    fit_mle,
    modirl_model,
    nuts_arguments,
    pointwise_log_likelihood,
    run_nuts,
)
from bayes_modirl.inference import nuts as nuts_module
from bayes_modirl.inference.point import simplex_tangent_basis
from bayes_modirl.inference.sufficient import collapse, rows_last
from tests.inference.synthetic import softmax_actions, unit_q_features

W_TRUE = np.array([0.5, 0.3, 0.2])
ETA_TRUE = 20.0
STRAIGHT = 2
BIAS_TRUE = 1.5 * (np.eye(5)[STRAIGHT] - 1 / 5)  # straight +1.5 nats against each other action
NUTS = {"draws": 400, "warmup": 300, "chains": 4}


def walker_data(seed: int, n_steps: int = 1500):
    rng = np.random.default_rng(seed)
    F = unit_q_features(rng, n_steps, ahead_sd={2: 15.0})
    return F, softmax_actions(rng, F, W_TRUE, ETA_TRUE, BIAS_TRUE)


def test_likelihood_with_bias_matches_numpy_and_collapsed_rows():
    rng = np.random.default_rng(0)
    F = unit_q_features(rng, 40)[rng.integers(0, 40, 300)]  # 300 steps on 40 rows
    actions = rng.integers(0, 5, 300)
    w, eta, bias = np.array([0.2, 0.5, 0.3]), 7.0, np.array([0.3, -0.1, 0.4, -0.2, -0.4])
    z = eta * np.einsum("tna,n->ta", F, w) + bias
    want = z[np.arange(300), actions] - np.log(np.exp(z).sum(axis=1))
    got = pointwise_log_likelihood(F, actions, w, eta, bias=bias)
    np.testing.assert_allclose(got, want, rtol=1e-5)
    rows = collapse(F, actions)
    assert rows.n_rows < 300
    F_rows, counts = rows_last(rows.F, rows.counts)
    total = counts_log_likelihood(F_rows, counts, w, eta, bias=bias)
    np.testing.assert_allclose(total, want.sum(), rtol=1e-5)
    # the NumPyro model's log density is the same on the steps and on the rows
    params = {"w": w, "eta": eta, "action_bias": bias}
    on_steps, _ = log_density(
        modirl_model, (F, actions, None, 1.0, None), {"bias_scale": 1.0}, params
    )
    on_rows, _ = log_density(
        modirl_model, (F_rows, None, None, 1.0, None), {"counts": counts, "bias_scale": 1.0}, params
    )
    np.testing.assert_allclose(on_steps, on_rows, rtol=1e-5)


def test_mle_with_bias_is_the_conditional_logit_with_alternative_constants():
    """Against an independent NumPy/SciPy fit of beta and the constants, unconstrained."""
    F, actions = walker_data(1, 1200)
    T, _, A = F.shape
    basis = simplex_tangent_basis(A)

    def negative_ll(x):
        z = np.einsum("tna,n->ta", F, x[:3]) + basis @ x[3:]
        z = z - z.max(axis=1, keepdims=True)
        return -(z[np.arange(T), actions] - np.log(np.exp(z).sum(axis=1))).sum()

    ref = scipy.optimize.minimize(
        negative_ll, np.ones(3 + A - 1), method="BFGS", options={"gtol": 1e-8}
    )
    assert np.all(ref.x[:3] > 0)  # inside the orthant, so the constrained MLE is the same point
    est = fit_mle(F, actions, action_bias=True)
    assert est.converged
    np.testing.assert_allclose(est.beta, ref.x[:3], rtol=1e-4)
    np.testing.assert_allclose(est.action_bias, basis @ ref.x[3:], atol=1e-4)
    assert abs(est.action_bias.sum()) < 1e-12
    assert est.log_likelihood == pytest.approx(-ref.fun, rel=1e-9)
    # Laplace standard errors: the truth within 3 of them
    assert np.all(np.abs(est.w - W_TRUE) < 3 * est.w_sd)
    assert np.all(np.abs(est.action_bias - BIAS_TRUE) < 3 * est.action_bias_sd)


def test_nuts_recovers_weights_and_bias_and_is_biased_without_it():
    F, actions = walker_data(2)
    with_bias = fit_arrays(F, actions, action_bias=True, seed=2, **NUTS).summary
    for part, truth in (("weights", W_TRUE), ("action_bias", BIAS_TRUE)):
        s = with_bias[part]
        assert np.all((np.array(s["hdi_low"]) <= truth) & (truth <= np.array(s["hdi_high"]))), part
    eta = with_bias["eta"]
    assert abs(eta["mean"] - ETA_TRUE) < 3 * eta["sd"]
    assert with_bias["diagnostics"]["warnings"] == []

    without = fit_arrays(F, actions, seed=2, **NUTS).summary
    assert without["action_bias"] is None
    z = (np.array(without["weights"]["mean"]) - W_TRUE) / np.array(without["weights"]["sd"])
    # the straight-ahead preference is credited to the walkway module
    assert z[2] > 4 and not without["weights"]["hdi_low"][2] <= W_TRUE[2]
    assert (
        with_bias["fit_quality"]["log_score_per_step"]
        > without["fit_quality"]["log_score_per_step"]
    )


def test_nuts_with_bias_compiles_once_and_keeps_float32_and_float64():
    F, actions = walker_data(3, 400)
    small = {"draws": 50, "warmup": 50, "chains": 1}
    dt = run_nuts(F, actions, **nuts_arguments(action_bias=True, seed=0, **small))
    size = nuts_module._sample._cache_size()
    F2, actions2 = walker_data(4, 400)
    dt2 = run_nuts(F2, actions2, **nuts_arguments(action_bias=True, seed=0, **small))
    assert nuts_module._sample._cache_size() == size
    assert dt["posterior"].dataset["action_bias"].dtype == np.float32
    assert dt2.attrs["action_bias"] == 1 and dt2.attrs["action_bias_scale"] == 1.0
    wide = run_nuts(
        F, actions, **nuts_arguments(action_bias=True, seed=0, x64=True, collapse=True, **small)
    )
    bias = wide["posterior"].dataset["action_bias"]
    assert bias.dtype == np.float64 and bias.dims == ("chain", "draw", "action")
    np.testing.assert_allclose(bias.sum("action"), 0.0, atol=1e-9)


@pytest.mark.parametrize("method", ["gridwalk", "paper-ml", "paper-rml"])
def test_estimators_without_a_bias_refuse_it(method):
    F, actions = walker_data(5, 100)
    with pytest.raises(InputError, match="action bias .* nuts, mle, vi, not with " + method):
        fit_arrays(F, actions, method=method, eta=20.0, action_bias=True)


def test_factorised_likelihood_refuses_a_bias():
    F, actions = walker_data(5, 100)
    with pytest.raises(InputError, match="factorised"):
        fit_arrays(F, actions, method="mle", eta=20.0, factorised=True, action_bias=True)
