"""Fit quality: log scores against the uniform and frequency baselines, pseudo-R², accuracy."""

import math
import warnings

import numpy as np
import pytest

from bayes_modirl.inference import FitQualityWarning, fit_arrays, fit_quality
from bayes_modirl.inference.fit_quality import mean_action_probs
from tests.inference.synthetic import dataset, unit_q_features

SMALL_NUTS = {"draws": 250, "warmup": 200, "chains": 2}


def slow_quality(probs, actions, mask):
    """The six numbers by plain loops over the real steps."""
    A = probs.shape[1]
    steps = [t for t in range(len(actions)) if mask[t]]
    counts = [0] * A
    for t in steps:
        counts[actions[t]] += 1
    freq = [c / len(steps) for c in counts]
    score = sum(math.log(probs[t, actions[t]]) for t in steps) / len(steps)
    marginal = sum(math.log(freq[actions[t]]) for t in steps) / len(steps)
    hits = 0
    for t in steps:
        best = 0
        for a in range(A):
            if probs[t, a] > probs[t, best]:
                best = a
        hits += best == actions[t]
    return {
        "log_score_per_step": score,
        "uniform_log_score": -math.log(A),
        "marginal_log_score": marginal,
        "pseudo_r2": 1 - score / -math.log(A),
        "accuracy": hits / len(steps),
        "baseline_accuracy": max(counts) / len(steps),
    }


def test_fit_quality_matches_a_slow_reference_and_ignores_padding():
    rng = np.random.default_rng(3)
    T, A = 400, 5
    probs = rng.dirichlet(np.ones(A), size=T)
    actions = rng.integers(0, A, T)
    mask = rng.random(T) < 0.7
    actions[~mask] = 4  # padding steps all "take" action 4: they must not count
    got = fit_quality(probs, actions, mask)
    want = slow_quality(probs, actions, mask)
    assert got.keys() == want.keys()
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-12), k
    assert fit_quality(probs, actions)["baseline_accuracy"] != got["baseline_accuracy"]


def test_mean_action_probs_is_the_mean_of_softmaxes_over_draws():
    rng = np.random.default_rng(4)
    F = rng.normal(size=(7, 3, 5))
    w = rng.dirichlet(np.ones(3), size=11)
    eta = rng.uniform(1, 20, 11)
    bias = rng.normal(size=(11, 5))
    want = np.zeros((7, 5))
    for d in range(11):
        for u in range(7):
            z = np.array([eta[d] * w[d] @ F[u, :, a] + bias[d, a] for a in range(5)])
            want[u] += np.exp(z - z.max()) / np.exp(z - z.max()).sum() / 11
    np.testing.assert_allclose(mean_action_probs(F, w, eta, bias), want, rtol=1e-4, atol=1e-7)
    # thinned to every fifth draw (indices 0, 5, 10) when at most 3 draws may be used
    thinned = mean_action_probs(F, w, eta, bias, max_values=3 * 7, min_draws=1)
    np.testing.assert_allclose(thinned, mean_action_probs(F, w[::5], eta[::5], bias[::5]))


@pytest.mark.parametrize("method", ["mle", "nuts"])
def test_random_actions_have_pseudo_r2_near_zero(method):
    rng = np.random.default_rng(5)
    F = unit_q_features(rng, 3000)
    actions = rng.integers(0, 5, len(F))
    options = SMALL_NUTS if method == "nuts" else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a poor fit, by construction
        res = fit_arrays(F, actions, method=method, seed=1, **options)
    quality = res.summary["fit_quality"]
    assert abs(quality["pseudo_r2"]) < 0.02, quality
    assert quality["uniform_log_score"] == pytest.approx(-math.log(5))
    freq = np.bincount(actions, minlength=5) / len(actions)
    assert quality["marginal_log_score"] == pytest.approx(np.sum(freq * np.log(freq)))


def test_softmax_walker_is_explained_and_the_summary_agrees_with_its_probabilities():
    F, actions = dataset(6, 1200, [0.5, 0.3, 0.2], 30.0)
    mask = np.arange(len(actions)) < 1000  # the last 200 steps are padding
    res = fit_arrays(F, actions, mask=mask, eta=30.0, method="nuts", seed=2, **SMALL_NUTS)
    quality = res.summary["fit_quality"]
    assert quality["pseudo_r2"] > 0.1
    assert quality["log_score_per_step"] > quality["marginal_log_score"]
    assert quality["accuracy"] > quality["baseline_accuracy"]
    post = res.datatree["posterior"].dataset
    w = post["w"].values.reshape(-1, 3)
    probs = mean_action_probs(F[mask], w, 30.0)
    assert quality == pytest.approx(fit_quality(probs, actions[mask]), rel=1e-12)
    assert not any("frequencies" in p for p in res.summary["diagnostics"]["warnings"])


def test_a_walker_who_mostly_goes_straight_is_flagged_as_a_poor_fit():
    rng = np.random.default_rng(7)
    F = unit_q_features(rng, 1500)
    actions = np.where(rng.random(len(F)) < 0.7, 2, rng.integers(0, 5, len(F)))
    with pytest.warns(FitQualityWarning, match="no better than their frequencies"):
        res = fit_arrays(F, actions, method="mle")
    quality = res.summary["fit_quality"]
    assert quality["log_score_per_step"] <= quality["marginal_log_score"]
    (problem,) = [p for p in res.summary["diagnostics"]["warnings"] if "frequencies" in p]
    assert "--action-bias" in problem and "encoding" in problem
