"""The likelihood against slow NumPy loops; stability; joint versus factorised (Eq. 14)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpyro.infer import log_likelihood as numpyro_log_likelihood
from numpyro.infer.util import log_density
from scipy.stats import dirichlet

from bayes_modirl.inference import (
    action_log_probs,
    log_likelihood,
    modirl_model,
    pointwise_log_likelihood,
    simulate_actions,
)
from bayes_modirl.inference.mle import fit_mle
from tests.inference.synthetic import dataset, unit_q_features


def loop_log_likelihood(F, actions, w, eta, factorised=False):
    """Eq. 10 with Eq. 13 (joint) or Eq. 14 (factorised), one step and action at a time."""
    T, N, A = F.shape
    out = np.zeros(T)
    for t in range(T):
        if factorised:
            for n in range(N):
                z = [eta * w[n] * F[t, n, b] for b in range(A)]
                m = max(z)
                out[t] += z[actions[t]] - (m + np.log(sum(np.exp(zb - m) for zb in z)))
        else:
            z = [eta * sum(w[n] * F[t, n, b] for n in range(N)) for b in range(A)]
            m = max(z)
            out[t] = z[actions[t]] - (m + np.log(sum(np.exp(zb - m) for zb in z)))
    return out


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(11)
    F = unit_q_features(rng, 40)
    actions = rng.integers(0, 5, size=40)
    w = rng.dirichlet(np.ones(3))
    return F, actions, w


@pytest.mark.parametrize("factorised", [False, True])
@pytest.mark.parametrize("eta", [0.3, 7.0, 60.0])
def test_matches_numpy_loop_in_float64(data, factorised, eta):
    F, actions, w = data
    expected = loop_log_likelihood(F, actions, w, eta, factorised)
    with jax.enable_x64(True):
        got = np.asarray(pointwise_log_likelihood(F, actions, w, eta, factorised=factorised))
        total = float(log_likelihood(F, actions, w, eta, factorised=factorised))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(total, expected.sum(), rtol=1e-12)


@pytest.mark.parametrize("factorised", [False, True])
@pytest.mark.parametrize("eta", [1.0, 1e3])
def test_float32_is_finite_and_accurate_up_to_eta_1e3(data, factorised, eta):
    F, actions, w = data
    expected = loop_log_likelihood(F, actions, w, eta, factorised)
    F32 = jnp.asarray(F, jnp.float32)
    got = np.asarray(pointwise_log_likelihood(F32, actions, w, eta, factorised=factorised))
    assert got.dtype == np.float32
    assert np.all(np.isfinite(got))
    # rounding of the logits themselves bounds the error: a few float32 ulps of their size
    logit_size = eta * np.abs(F).max(axis=(1, 2)) * (F.shape[1] if factorised else 1)
    tolerance = 8 * np.finfo(np.float32).eps * logit_size + 1e-6
    np.testing.assert_array_less(np.abs(got - expected), tolerance)
    if eta == 1e3:  # a naive softmax overflows here
        with np.errstate(over="ignore", invalid="ignore"):
            naive = np.log(np.exp(eta * (F * w[:, None]).sum(1)).sum(1))
        assert not np.all(np.isfinite(naive))


def test_mask_drops_steps(data):
    F, actions, w = data
    mask = np.arange(len(actions)) % 3 != 0
    pointwise = np.asarray(pointwise_log_likelihood(F, actions, w, 5.0, mask=mask))
    assert np.all(pointwise[~mask] == 0)
    np.testing.assert_allclose(
        float(log_likelihood(F, actions, w, 5.0, mask=mask)),
        float(log_likelihood(F[mask], actions[mask], w, 5.0)),
        rtol=1e-6,
    )


def test_joint_rows_are_distributions_and_factorised_rows_are_not(data):
    F, _, w = data
    joint = np.exp(np.asarray(action_log_probs(F, w, 5.0)))
    fact = np.exp(np.asarray(action_log_probs(F, w, 5.0, factorised=True)))
    np.testing.assert_allclose(joint.sum(1), 1.0, rtol=1e-5)
    # a product of N >= 2 softmaxes, each < 1, sums to less than one over actions
    assert np.all(fact.sum(1) < 1 - 1e-3)


def test_factorised_and_joint_agree_for_one_module():
    rng = np.random.default_rng(3)
    F = unit_q_features(rng, 30, spreads=(0.5,))
    actions = rng.integers(0, 5, size=30)
    for eta in (0.5, 20.0):
        np.testing.assert_allclose(
            np.asarray(pointwise_log_likelihood(F, actions, [1.0], eta, factorised=True)),
            np.asarray(pointwise_log_likelihood(F, actions, [1.0], eta)),
            rtol=1e-6,
        )


def test_factorised_and_joint_differ_by_the_normalisers(data):
    """log L_fact - log L = sum_t [lse_b eta sum_n w_n F - sum_n lse_b eta w_n F] (not 0)."""
    F, actions, w = data
    eta = 8.0
    with jax.enable_x64(True):
        diff = float(
            log_likelihood(F, actions, w, eta, factorised=True) - log_likelihood(F, actions, w, eta)
        )
    lse = lambda z: np.log(np.exp(z).sum(-1))  # noqa: E731 - small values, no overflow
    expected = np.sum(lse(eta * np.einsum("tna,n->ta", F, w)) - lse(eta * w[:, None] * F).sum(1))
    np.testing.assert_allclose(diff, expected, rtol=1e-10)
    assert abs(diff) > 1.0


def test_factorised_likelihood_is_inconsistent_for_the_joint_model():
    """On many steps from the joint model, its MLE finds the truth and Eq. 14's does not."""
    w_true, eta = np.array([0.5, 0.3, 0.2]), 30.0
    F, actions = dataset(5, 20000, w_true, eta)
    joint = fit_mle(F, actions, eta=eta)
    fact = fit_mle(F, actions, eta=eta, factorised=True)
    assert joint.converged and fact.converged
    assert np.all(np.abs(joint.w - w_true) < 4 * joint.w_sd)
    assert np.max(np.abs(fact.w - w_true) / fact.w_sd) > 10


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_modules=st.integers(1, 4),
    n_actions=st.integers(2, 6),
    eta=st.floats(0.01, 500.0),
)
def test_pointwise_matches_loop_for_any_shape(seed, n_modules, n_actions, eta):
    rng = np.random.default_rng(seed)
    F = rng.normal(size=(7, n_modules, n_actions))
    actions = rng.integers(0, n_actions, size=7)
    w = rng.dirichlet(np.ones(n_modules))
    with jax.enable_x64(True):
        for factorised in (False, True):
            np.testing.assert_allclose(
                np.asarray(pointwise_log_likelihood(F, actions, w, eta, factorised=factorised)),
                loop_log_likelihood(F, actions, w, eta, factorised),
                rtol=1e-9,
                atol=1e-9,
            )


@pytest.mark.parametrize("factorised", [False, True])
def test_model_pointwise_log_likelihood_is_the_likelihood(data, factorised):
    F, actions, _ = data
    rng = np.random.default_rng(8)
    w = rng.dirichlet(np.ones(3), size=6)
    eta = rng.uniform(1, 20, size=6)
    model_ll = numpyro_log_likelihood(
        modirl_model, {"w": w, "eta": eta}, F, actions, factorised=factorised
    )["action"]
    for i in range(6):
        np.testing.assert_allclose(
            np.asarray(model_ll[i]),
            np.asarray(pointwise_log_likelihood(F, actions, w[i], eta[i], factorised=factorised)),
            rtol=1e-5,
        )


@pytest.mark.parametrize("alpha", [1.0, 0.5, (2.0, 1.0, 3.0)])
def test_model_log_density_is_prior_plus_masked_likelihood(data, alpha):
    """Joint density = Dirichlet log pdf + log likelihood of the unmasked steps (eta fixed)."""
    F, actions, w = data
    mask = np.arange(len(actions)) >= 10
    with jax.enable_x64(True):
        density, _ = log_density(
            modirl_model, (F, actions, mask, jnp.asarray(alpha), 6.0), {}, {"w": jnp.asarray(w)}
        )
        expected = dirichlet.logpdf(w, np.broadcast_to(alpha, (3,))) + float(
            log_likelihood(F[10:], actions[10:], w, 6.0)
        )
    np.testing.assert_allclose(float(density), expected, rtol=1e-10)


def test_simulated_actions_follow_the_softmax():
    rng = np.random.default_rng(4)
    F = np.repeat(unit_q_features(rng, 1), 20000, axis=0)  # one state, many draws
    w = np.array([0.6, 0.1, 0.3])
    actions = np.asarray(simulate_actions(jax.random.key(0), F, w, 10.0))
    p = np.exp(np.asarray(action_log_probs(F[:1], w, 10.0))[0])
    freq = np.bincount(actions, minlength=5) / len(actions)
    np.testing.assert_array_less(np.abs(freq - p), 4 * np.sqrt(p * (1 - p) / len(actions)) + 1e-12)
