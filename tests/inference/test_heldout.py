"""Held-out fit quality by trial (inference/heldout.py); every fit's is tested in
tests/workflow/test_fit_quality.py."""

import numpy as np
import pytest

from bayes_modirl.inference.heldout import heldout_by_trial, heldout_problems
from bayes_modirl.inference.mle import Priors, fit_mle
from bayes_modirl.inference.model import ACTION_BIAS_SCALE, ETA_PRIOR
from bayes_modirl.workflow.fit import subject_arrays, trial_codes
from bayes_modirl.workflow.simulate import simulate_study


@pytest.fixture(scope="module")
def walkers(qtables):
    """Two walkers of three 200-step trials: one led by the modules (η = 30), one that
    keeps to its own action preferences (η = 0.3, a bias of up to 2.5 nats)."""
    led = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=3, n_steps=200, seed=1, qtables=qtables)
    own = simulate_study(
        [0.5, 0.3, 0.2], 0.3, n_trials=3, n_steps=200, seed=1, qtables=qtables,
        action_bias=[1.0, 0.0, 1.5, 0.0, -2.5],
    )  # fmt: skip
    return {"led": led, "own": own}


def _arrays(study, qtables):
    F, actions, _ = subject_arrays(study.steps.assign(subject="all"), qtables, ["all"])
    return F[0], actions[0], trial_codes(study.steps)


#: NUTS's priors, which the held-out folds use
MODEL_PRIORS = Priors(ETA_PRIOR, ACTION_BIAS_SCALE)


def _log_softmax(z):
    return (
        z
        - np.log(np.exp(z - z.max(-1, keepdims=True)).sum(-1, keepdims=True))
        - z.max(-1, keepdims=True)
    )


def test_each_trial_is_scored_by_a_fit_of_the_others(walkers, qtables):
    """Independent reference: per trial, the MLE of the other trials' steps alone (no mask,
    no padding), its log softmax in NumPy on the trial's steps, and the other trials'
    action frequencies with half a count added."""
    F, actions, trials = _arrays(walkers["led"], qtables)
    held = heldout_by_trial(F, actions, trials, eta=None, action_bias=True)
    model = alone = 0.0
    d = []
    for k in np.unique(trials):
        train, test = trials != k, trials == k
        est = fit_mle(F[train], actions[train], action_bias=True, priors=MODEL_PRIORS)
        logits = est.eta * np.einsum("tna,n->ta", F[test], est.w) + est.action_bias
        m = _log_softmax(logits)[np.arange(test.sum()), actions[test]].sum()
        counts = np.bincount(actions[train], minlength=5) + 0.5
        b = np.log(counts / counts.sum())[actions[test]].sum()
        model, alone = model + m, alone + b
        d.append(m - b)
    T = len(actions)
    assert held["n_folds"] == 3 and "3-fold" in held["method"]
    assert held["log_score_per_step"] == pytest.approx(model / T, abs=2e-4)
    assert held["bias_only_log_score_per_step"] == pytest.approx(alone / T, rel=1e-9)
    assert held["uniform_log_score"] == pytest.approx(-np.log(5))
    assert held["difference"] == pytest.approx((model - alone) / T, abs=2e-4)
    assert held["difference_se"] == pytest.approx(np.sqrt(3 * np.var(d, ddof=1)) / T, rel=1e-2)


def test_the_modules_beat_the_preferences_only_where_they_lead(walkers, qtables):
    led = heldout_by_trial(*_arrays(walkers["led"], qtables), action_bias=True)
    own = heldout_by_trial(*_arrays(walkers["own"], qtables), action_bias=True)
    assert led["difference"] > 4 * led["difference_se"]
    assert abs(own["difference"]) < 2 * own["difference_se"]
    assert own["bias_only_log_score_per_step"] > own["uniform_log_score"] + 0.1
    assert heldout_problems(led) == []
    (problem,) = heldout_problems(own)
    assert "within 2 standard errors" in problem and "per step" in problem


def test_one_trial_has_nothing_to_hold_out(walkers, qtables):
    F, actions, trials = _arrays(walkers["led"], qtables)
    one = trials == trials[0]
    assert heldout_by_trial(F[one], actions[one], trials[one]) is None
    # padding steps are not a trial
    mask = one.copy()
    assert heldout_by_trial(F, actions, trials, mask=mask) is None


def _log_posterior(F, actions, w, eta, bias, prior):
    """NumPy: the softmax log likelihood plus the log-normal density of η and the normal
    density of the bias (scale 1) on the orthonormal zero-sum coordinates."""
    logits = eta * np.einsum("tna,n->ta", F, w) + bias
    ll = _log_softmax(logits)[np.arange(len(actions)), actions].sum()
    mu, sigma = prior
    return ll - np.log(eta) - (np.log(eta) - mu) ** 2 / (2 * sigma**2) - np.sum(bias**2) / 2


def test_a_trial_whose_likelihood_has_no_maximum_is_scored_at_the_posterior_mode(qtables):
    """In the first of these two 150-step trials the obstacle module's best action is
    taken at every step where it has one, so the likelihood grows without end as η does
    (the maximum-likelihood η runs past 10^4 with the obstacle's weight 1), and the other
    trial scored at that η lost about 21 nats per step. With the model's priors the fold
    has a finite mode, the held-out modules beat the preferences, and that mode is a
    maximum of the log posterior computed in NumPy (no direction of the weights, η or the
    bias raises it)."""
    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=150, seed=1, qtables=qtables)
    F, actions, trials = _arrays(study, qtables)
    first = trials == trials[0]
    runaway = fit_mle(F[first], actions[first], action_bias=True)
    assert runaway.eta > 1e4 and runaway.method == "mle"
    mode = fit_mle(F[first], actions[first], action_bias=True, priors=MODEL_PRIORS)
    assert mode.method == "map" and 10 < mode.eta < 300
    # the reported log likelihood is the likelihood's, without the priors
    logits = mode.eta * np.einsum("tna,n->ta", F[first], mode.w) + mode.action_bias
    ll = _log_softmax(logits)[np.arange(first.sum()), actions[first]].sum()
    assert mode.log_likelihood == pytest.approx(ll, rel=1e-6)
    args = (F[first], actions[first])
    best = _log_posterior(*args, mode.w, mode.eta, mode.action_bias, ETA_PRIOR)
    basis = np.linalg.qr(np.eye(5) - 0.2)[0][:, :4]
    rng = np.random.default_rng(0)
    for _ in range(20):
        beta = mode.eta * mode.w * np.exp(1e-3 * rng.normal(size=3))
        bias = mode.action_bias + basis @ (1e-3 * rng.normal(size=4))
        other = _log_posterior(*args, beta / beta.sum(), beta.sum(), bias, ETA_PRIOR)
        assert other < best + 1e-9
    held = heldout_by_trial(F, actions, trials, action_bias=True)
    assert held["difference"] > 4 * held["difference_se"] > 0
    assert "posterior mode" in held["method"] and "log-normal(2.3, 1.5)" in held["method"]


def test_a_free_gamma_fit_refits_the_gammas_in_each_fold(qtables):
    """Independent reference for free γ: per trial, the free-γ MLE of the other trials'
    steps alone (no padding), the unit Q-values at its γ from the splines evaluated in
    NumPy, and their log softmax in NumPy on the trial's steps."""
    from bayes_modirl.inference.gamma_splines import FreeGamma, q_at_gamma
    from bayes_modirl.workflow.fit import subject_states
    from bayes_modirl.world.qgamma import gamma_qtables

    tables = gamma_qtables()
    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=200, seed=3, qtables=qtables)
    states = subject_states(study.steps.assign(subject="all"), qtables.modules, ["all"])[0]
    _, actions, trials = _arrays(study, qtables)
    held = heldout_by_trial(None, actions, trials, eta=30.0, gamma=FreeGamma(tables, states))
    model = 0.0
    for k in np.unique(trials):
        train, test = trials != k, trials == k
        est = fit_mle(None, actions[train], eta=30.0, gamma=FreeGamma(tables, states[train]))
        Q = q_at_gamma(tables.coefficients, tables.knots, est.gamma, xp=np)  # (N, S, A)
        F = Q[np.arange(Q.shape[0]), states[test]]  # (T, N, A)
        logits = 30.0 * np.einsum("tna,n->ta", F, est.w)
        model += _log_softmax(logits)[np.arange(test.sum()), actions[test]].sum()
    assert held["n_folds"] == 2 and "γ refitted" in held["method"]
    assert held["log_score_per_step"] == pytest.approx(model / len(actions), abs=2e-4)
    # the η = 30 walker's modules beat its action frequencies on the trial left out
    assert held["difference"] > 0
