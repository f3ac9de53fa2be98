"""The cohort layer of the hierarchical model: coordinates, densities, Laplace whitening."""

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
import pytest
from scipy.special import log_softmax, logsumexp

from bayes_modirl.inference.cohort import (
    Laplace,
    choose_centring,
    cohort_arrays,
    conditional_whitening,
    logistic_normal_scale,
    split_coordinates,
    subject_blocks,
    subject_laplace,
    subject_parameters,
    zero_sum_basis,
)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_zero_sum_basis_is_orthonormal_and_sums_to_zero(n):
    V = zero_sum_basis(n)
    np.testing.assert_allclose(V.T @ V, np.eye(n - 1), atol=1e-12)
    np.testing.assert_allclose(V.sum(axis=0), 0.0, atol=1e-12)


def test_subject_parameters_round_trip():
    """ψ = (Vᵀ log w, log η, V_Aᵀ b) gives back log β = log w + log η and b."""
    rng = np.random.default_rng(0)
    N, A = 3, 5
    w = rng.dirichlet(np.ones(N), size=4)
    eta = rng.uniform(5, 50, 4)
    b = rng.normal(size=(4, A))
    b -= b.mean(axis=1, keepdims=True)
    psi = np.concatenate(
        [np.log(w) @ zero_sum_basis(N), np.log(eta)[:, None], b @ zero_sum_basis(A)], axis=1
    )
    log_beta, bias = subject_parameters(psi, N, A, None, True)
    np.testing.assert_allclose(log_beta, np.log(w) + np.log(eta)[:, None], rtol=1e-5)
    np.testing.assert_allclose(bias, b, atol=1e-5)
    log_beta, bias = subject_parameters(psi[:, : N - 1], N, A, 30.0, False)
    np.testing.assert_allclose(log_beta, np.log(w) + np.log(30.0), rtol=1e-5)
    assert bias is None


def test_logistic_normal_covariance_is_the_defining_process():
    """y = Vᵀ clr(μ + σ ⊙ z), z zero-sum standard normal, has the covariance the model uses."""
    rng = np.random.default_rng(1)
    N = 4
    sigma = np.array([0.3, 1.2, 0.7, 2.0])
    V = zero_sum_basis(N)
    z = rng.standard_normal((200_000, N))
    z -= z.mean(axis=1, keepdims=True)  # numpyro's ZeroSumNormal(1)
    x = sigma * z
    y = (x - x.mean(axis=1, keepdims=True)) @ V
    L = np.asarray(logistic_normal_scale(jnp.asarray(sigma)))
    cov = L @ L.T
    # Monte Carlo standard error of a covariance entry ≈ sqrt((c_ii c_jj + c_ij²) / n)
    se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / len(y))
    assert np.all(np.abs(np.cov(y.T) - cov) < 5 * se)


def test_dirichlet_density_of_clr_coordinates_integrates_to_a_constant():
    """log Dir(w) + Σ log w is a density of y = Vᵀ log w: its integral over y does not
    depend on the Dirichlet's parameters (the Jacobian is right)."""
    V = zero_sum_basis(3)
    g = np.linspace(-12, 12, 801)
    Y = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    log_w = log_softmax(Y @ V.T, axis=-1)
    totals = []
    for alpha in ([1.0, 1.0, 1.0], [8.0, 3.0, 2.0], [2.5, 0.9, 6.0]):
        lp = np.asarray(dist.Dirichlet(jnp.asarray(alpha)).log_prob(jnp.exp(log_w)))
        totals.append(logsumexp(lp + log_w.sum(-1)) + 2 * np.log(g[1] - g[0]))
    np.testing.assert_allclose(totals, totals[0], atol=2e-3)


def _subject_steps(rng, w, eta, T, bias=None):
    """One subject's random features and softmax actions."""
    F = rng.normal(0, 1, (T, 3, 5))
    logits = eta * np.einsum("tna,n->ta", F, w) + (0 if bias is None else bias)
    p = np.exp(log_softmax(logits, -1))
    actions = np.array([rng.choice(5, p=row) for row in p])
    return F, actions


def test_laplace_mode_and_curvature():
    """The mode lies within a few Laplace sds of the truth for every subject, and the
    inverse curvature matches a finite-difference Hessian of the log-likelihood."""
    rng = np.random.default_rng(2)
    truth = [(np.array([0.6, 0.3, 0.1]), 20.0), (np.array([0.2, 0.2, 0.6]), 40.0)]
    parts = [_subject_steps(rng, w, eta, 1500) for w, eta in truth]
    F = np.stack([p[0] for p in parts])
    actions = np.stack([p[1] for p in parts])
    data = cohort_arrays(F, actions, np.ones(actions.shape, bool))
    lap = subject_laplace(data.F, data.counts, eta=None, action_bias=False)
    V = zero_sum_basis(3)
    for s, (w, eta) in enumerate(truth):
        psi = np.concatenate([np.log(w) @ V, [np.log(eta)]])
        z = np.linalg.solve(np.linalg.cholesky(lap.cov[s]), psi - lap.loc[s])
        assert np.sum(z**2) < 16.3  # chi-square(3) at 0.999

    def ll(psi, s):
        log_beta, _ = subject_parameters(psi, 3, 5, None, False)
        logits = np.einsum("tna,n->ta", F[s], np.exp(np.asarray(log_beta, np.float64)))
        prior = 0.5 * np.sum(((psi - np.array([0, 0, np.log(10.0)])) / 3.0) ** 2)
        return np.take_along_axis(log_softmax(logits, -1), actions[s][:, None], -1).sum() - prior

    with jax.enable_x64(True):
        h = 1e-4
        for s in range(2):
            x0 = lap.loc[s]
            H = np.zeros((3, 3))
            for i in range(3):
                for j in range(3):
                    ei, ej = np.eye(3)[i] * h, np.eye(3)[j] * h
                    H[i, j] = (
                        ll(x0 + ei + ej, s) - ll(x0 + ei - ej, s)
                        - ll(x0 - ei + ej, s) + ll(x0 - ei - ej, s)
                    ) / (4 * h * h)  # fmt: skip
            np.testing.assert_allclose(np.linalg.inv(-H), lap.cov[s], rtol=1e-3)


def test_conditional_whitening_reproduces_the_conditional_gaussian():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(2, 5, 5))
    cov = A @ np.swapaxes(A, 1, 2) + np.eye(5)
    lap = Laplace(rng.normal(size=(2, 5)), cov)
    c, n = np.array([0, 1, 4]), np.array([2, 3])
    wh = conditional_whitening(lap, c, n)
    for s in range(2):
        s_cc, s_cn, s_nn = cov[s][np.ix_(c, c)], cov[s][np.ix_(c, n)], cov[s][np.ix_(n, n)]
        np.testing.assert_allclose(wh.regression[s], s_cn @ np.linalg.inv(s_nn), rtol=1e-10)
        L = wh.scale_tril[s]
        np.testing.assert_allclose(L @ L.T + wh.regression[s] @ s_nn @ wh.regression[s].T, s_cc)


def test_centring_follows_the_spread_against_the_noise():
    """Subjects whose η differs far more than one estimate's noise: centred; all alike:
    non-centred."""
    rng = np.random.default_rng(4)
    S = 40
    blocks = subject_blocks(3, 5, eta_free=True, action_bias=False)
    cov = np.tile(np.diag([0.01, 0.01, 0.01])[None], (S, 1, 1))
    loc = np.zeros((S, 3))
    loc[:, :2] = rng.normal(0, 0.5, (S, 2))  # weights spread 0.5 against noise 0.1
    loc[:, 2] = np.log(30) + rng.normal(0, 0.1, S)  # eta: noise only
    group = np.zeros(S, int)
    assert choose_centring(Laplace(loc, cov), group, blocks) == ("eta",)
    # two groups far apart in the weights but alike within: the spread is within groups
    loc2 = loc.copy()
    loc2[:, :2] = rng.normal(0, 0.1, (S, 2)) + np.where(np.arange(S) < 20, -3, 3)[:, None]
    two = (np.arange(S) >= 20).astype(int)
    assert choose_centring(Laplace(loc2, cov), two, blocks) == ("weights", "eta")
    # few subjects: non-centred throughout
    assert choose_centring(Laplace(loc[:2], cov[:2]), group[:2], blocks) == ("weights", "eta")


def test_split_coordinates():
    blocks = subject_blocks(3, 5, eta_free=True, action_bias=True)
    assert blocks == {"weights": (0, 2), "eta": (2, 3), "bias": (3, 7)}
    assert split_coordinates(blocks, ("eta",), "logistic-normal") == (
        ("eta",),
        [0, 1, 3, 4, 5, 6],
        [2],
    )
    # a Dirichlet population has no location-scale form: its weights stay centred
    assert split_coordinates(blocks, ("weights", "bias"), "dirichlet")[0] == ("bias",)
