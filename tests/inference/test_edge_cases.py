"""Numerical edge cases: large eta, float32 against float64, uninformative states, a zero
weight, a demonstrator who always does the same thing, a single step. Every estimator must
return finite numbers (strict JSON), and warn where the weights are not identified."""

import json
import warnings

import arviz_stats
import jax
import numpy as np
import pytest

from bayes_modirl.inference import (
    IdentifiabilityWarning,
    fit_arrays,
    fit_mle,
    log_likelihood,
    nuts_arguments,
    run_nuts,
)
from tests.inference.synthetic import dataset

# one NUTS compilation per eta mode for every test here: steps <= 64 share a shape bucket
NUTS = {"draws": 300, "warmup": 200, "chains": 2}
T = 60
METHODS = {
    "nuts": dict(NUTS, eta=20.0),
    "nuts-free": dict(NUTS, eta=None),
    "gridwalk": {"eta": 20.0, "draws": 1000},
    "mle": {"eta": 20.0},
    "mle-free": {"eta": None},
    "paper-ml": {"eta": 20.0},
}


def _fit(F, actions, name, **override):
    options = {**METHODS[name], **override}
    method = name.removesuffix("-free")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sampler and identifiability warnings are tested apart
        return fit_arrays(F, actions, method=method, seed=1, **options)


def _assert_finite(summary, simplex=True):
    """Strict JSON, finite weights summing to one (and on the simplex, except for Eq. 20)."""
    text = json.dumps(summary, allow_nan=False)  # raises on NaN or infinity
    w = np.array(summary["weights"]["mean"], dtype=float)
    assert np.all(np.isfinite(w)), w
    assert not simplex or np.all(w >= -1e-6), w
    np.testing.assert_allclose(w.sum(), 1.0, atol=1e-4)
    return text


def _numpy_log_likelihood(F, actions, w, eta):
    """Slow float64 loop over steps (independent of the JAX code)."""
    total = 0.0
    for t in range(len(F)):
        logits = eta * (np.asarray(w, float) @ np.asarray(F[t], float))
        top = logits.max()
        total += logits[actions[t]] - top - np.log(np.sum(np.exp(logits - top)))
    return total


@pytest.mark.parametrize("eta", [1.0, 30.0, 300.0, 1000.0])
def test_likelihood_is_finite_and_accurate_up_to_eta_1000(eta):
    F, actions = dataset(101, T, (0.5, 0.3, 0.2), eta)
    w = np.array([0.5, 0.3, 0.2])
    reference = _numpy_log_likelihood(F, actions, w, eta)
    got32 = float(log_likelihood(F.astype(np.float32), actions, w, eta))
    with jax.enable_x64(True):
        got64 = float(log_likelihood(F, actions, w, eta))
    assert np.isfinite(got32) and np.isfinite(reference)
    np.testing.assert_allclose(got64, reference, rtol=1e-12, atol=1e-9)
    # float32: each logit eta * Q (up to eta * max|F|) is rounded, T times
    atol = 4 * T * np.finfo(np.float32).eps * eta * np.abs(F).max()
    np.testing.assert_allclose(got32, reference, rtol=0, atol=atol)


@pytest.mark.parametrize("name", list(METHODS))
def test_every_estimator_is_finite_at_eta_1000(name):
    F, actions = dataset(102, T, (0.5, 0.3, 0.2), 1000.0)
    eta = None if METHODS[name]["eta"] is None else 1000.0
    _assert_finite(_fit(F, actions, name, eta=eta).summary)


def test_float32_and_float64_features_give_the_same_fit():
    F, actions = dataset(103, T, (0.5, 0.3, 0.2), 20.0)
    F32 = F.astype(np.float32)
    mle64, mle32 = fit_mle(F, actions, eta=20.0), fit_mle(F32, actions, eta=20.0)
    assert np.all(np.abs(mle64.w - mle32.w) < 1e-3 * mle64.w_sd), (mle64.w, mle32.w)
    fits = [run_nuts(G, actions, **nuts_arguments(eta=20.0, seed=4, **NUTS)) for G in (F, F32)]
    means = [d["posterior"]["w"].mean(("chain", "draw")).values for d in fits]
    mcse = [arviz_stats.mcse(d, var_names=["w"])["w"].values for d in fits]
    assert np.all(np.abs(means[0] - means[1]) < 4 * np.hypot(*mcse)), (means, mcse)


@pytest.mark.parametrize("name", list(METHODS))
def test_states_with_identical_action_values(name):
    """Steps where a module's Q-values are the same for every action are harmless."""
    F, actions = dataset(104, T, (0.5, 0.3, 0.2), 20.0)
    F[::2, 1, :] = F[::2, 1, :1]  # obstacle module indifferent on half the steps
    F[::5, :, :] = 1.0  # and every module indifferent on every fifth step
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        res = fit_arrays(F, actions, method="mle", eta=20.0)
    assert res.summary["diagnostics"]["warnings"] == []
    _assert_finite(_fit(F, actions, name).summary)


@pytest.mark.parametrize("name", ["nuts", "gridwalk", "mle"])
def test_a_module_with_zero_true_weight(name):
    F, actions = dataset(105, T, (0.7, 0.3, 0.0), 20.0)
    summary = _fit(F, actions, name).summary
    _assert_finite(summary)
    low, high = summary["weights"]["hdi_low"][2], summary["weights"]["hdi_high"][2]
    if low is not None:  # the truth, on the boundary, is inside the interval
        assert low <= 0.02 and high > 0.0


@pytest.mark.parametrize("name", list(METHODS))
def test_a_demonstrator_who_always_takes_the_same_action(name):
    F, _ = dataset(106, T, (0.5, 0.3, 0.2), 20.0)
    same = np.full(T, 2)
    options = {**METHODS[name]}
    with pytest.warns(IdentifiabilityWarning, match=f"all {T} observed actions are action 2"):
        res = fit_arrays(F, same, method=name.removesuffix("-free"), seed=1, **options)
    _assert_finite(res.summary)
    assert res.summary["diagnostics"]["warnings"][0].startswith(f"all {T} observed actions")


@pytest.mark.parametrize("name", list(METHODS))
def test_a_single_step(name):
    F, actions = dataset(107, 1, (0.5, 0.3, 0.2), 20.0)
    res = _fit(F, actions, name)
    _assert_finite(res.summary, simplex=name != "paper-ml")  # Eq. 20 leaves w unbounded
    assert res.summary["n_steps"] == 1
    assert any("all 1 observed actions" in p for p in res.summary["diagnostics"]["warnings"])
