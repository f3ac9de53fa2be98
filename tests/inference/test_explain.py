"""explain_steps: the model's probabilities and credits step by step, against a NumPy loop,
and the driver on walkers whose modules matter in different parts of a trial."""

import numpy as np
import pytest

from bayes_modirl.inference import fit_arrays
from bayes_modirl.inference.explain import explain_steps
from tests.inference.synthetic import unit_q_features


def _loop(F, actions, w, eta, bias):
    """The posterior mean probabilities and credits, one step and one draw at a time."""
    T, N, A = F.shape
    p = np.zeros((T, A))
    credit = np.zeros((T, N))
    for s in range(len(w)):
        for t in range(T):
            logits = [eta[s] * sum(w[s, n] * F[t, n, a] for n in range(N)) + bias[s, a]
                      for a in range(A)]  # fmt: skip
            e = np.exp(np.array(logits) - max(logits))
            p[t] += e / e.sum() / len(w)
            for n in range(N):
                credit[t, n] += eta[s] * w[s, n] * (F[t, n, actions[t]] - F[t, n].mean()) / len(w)
    return p, credit


def test_probabilities_and_credits_equal_a_numpy_loop():
    rng = np.random.default_rng(0)
    F = unit_q_features(rng, 40)
    actions = rng.integers(0, 5, 40)
    w = rng.dirichlet(np.ones(3), 30)
    eta = rng.uniform(5, 40, 30)
    bias = rng.normal(0, 0.5, (30, 5))
    bias -= bias.mean(axis=1, keepdims=True)
    e = explain_steps(F, actions, w, eta, bias)
    p, credit = _loop(F, actions, w, eta, bias)
    np.testing.assert_allclose(e["p"], p, rtol=1e-10)
    np.testing.assert_allclose(e["credit"], credit, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(e["p_chosen"], p[np.arange(40), actions])
    np.testing.assert_allclose(e["surprise"], -np.log(p[np.arange(40), actions]))
    np.testing.assert_allclose(e["credit_bias"], bias[:, actions].mean(axis=0))
    assert np.all(e["p_chosen_low"] <= e["p_chosen"]) and np.all(
        e["p_chosen"] <= e["p_chosen_high"]
    )
    # the credits and the bias's share add up to the chosen logit above the mean logit
    logit = np.einsum("sn,tna->sta", eta[:, None] * w, F) + bias[:, None]
    above = (logit[:, np.arange(40), actions] - logit.mean(axis=2)).mean(axis=0)
    np.testing.assert_allclose(e["credit"].sum(axis=1) + e["credit_bias"], above, rtol=1e-9)


@pytest.mark.parametrize("seed", [1, 2])
def test_the_driver_follows_the_module_that_matters_there(seed):
    """A walker whose walkway module alone varies across actions in the first half of the
    trial and whose obstacle module alone in the second, fitted by NUTS: the walkway drives
    most steps of the first half and the obstacle most of the second, and neither ever
    drives a step of the other half."""
    rng = np.random.default_rng(seed)
    T = 600
    F = unit_q_features(rng, T)
    half = np.arange(T) < T // 2
    F[half, 1] = F[half, 1].mean(axis=1, keepdims=True)  # no obstacle in the first half
    F[:, 0] = F[:, 0].mean(axis=1, keepdims=True)  # the target never matters
    F[~half, 2] = F[~half, 2].mean(axis=1, keepdims=True)  # the walkway leaves
    w_true, eta_true = np.array([0.2, 0.4, 0.4]), 30.0
    logits = eta_true * np.einsum("n,tna->ta", w_true, F)
    p = np.exp(logits - logits.max(axis=1, keepdims=True))
    actions = np.array([rng.choice(5, p=q / q.sum()) for q in p])
    res = fit_arrays(F, actions, method="nuts", seed=seed, draws=300, warmup=300, chains=2)
    post = res.datatree["posterior"].dataset
    w = post["w"].stack(s=("chain", "draw")).transpose("s", "module").values
    eta = post["eta"].stack(s=("chain", "draw")).values
    driver = explain_steps(F, actions, w, eta)["driver"]
    assert np.mean(driver[half] == 2) > 0.6 and np.mean(driver[~half] == 1) > 0.6
    assert not np.any(driver[half] == 1) and not np.any(driver[~half] == 2)
