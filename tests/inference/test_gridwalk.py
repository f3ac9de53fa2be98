"""Gridwalk (Algorithm 1): the grid, its prior, the kernel, and draws against the exact grid."""

import math

import arviz_stats
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr
from scipy.stats import betabinom, chisquare

from bayes_modirl.errors import InputError
from bayes_modirl.inference import gridwalk_arguments
from bayes_modirl.inference.gridwalk import (
    GridwalkState,
    build_kernel,
    grid_counts,
    grid_index,
    grid_log_prior,
    grid_posterior,
    run_gridwalk,
    simplex_grid,
)
from tests.inference.synthetic import dataset


@pytest.mark.parametrize(
    ("n_modules", "delta"), [(1, 0.1), (2, 0.25), (3, 0.05), (4, 0.1), (5, 0.2)]
)
def test_grid_is_every_point_with_multiples_of_delta_summing_to_one(n_modules, delta):
    grid = simplex_grid(n_modules, delta)
    k = round(1 / delta)
    assert grid.shape == (math.comb(k + n_modules - 1, n_modules - 1), n_modules)
    np.testing.assert_allclose(grid.sum(axis=1), 1.0)
    assert np.all(grid >= 0)
    np.testing.assert_allclose(grid / delta, np.rint(grid / delta), atol=1e-9)
    assert len(np.unique(np.rint(grid / delta), axis=0)) == len(grid)
    counts = grid_counts(n_modules, delta)
    np.testing.assert_array_equal(grid_index(counts, k), np.arange(len(grid)))
    np.testing.assert_array_equal(
        np.asarray(grid_index(jnp.asarray(counts), k)), np.arange(len(grid))
    )


@pytest.mark.parametrize("delta", [0.3, 0.0, 1.5])
def test_grid_step_must_divide_one(delta):
    with pytest.raises(InputError, match="delta"):
        simplex_grid(3, delta)


@pytest.mark.parametrize("alpha", [0.3, 1.0, 2.5])
def test_grid_prior_is_the_beta_binomial_for_two_modules(alpha):
    counts = grid_counts(2, 0.05)
    expected = betabinom.logpmf(counts[:, 0], 20, alpha, alpha)
    np.testing.assert_allclose(grid_log_prior(counts, alpha), expected, rtol=1e-10)


@pytest.mark.parametrize("alpha", [0.2, 0.5, 1.0, (3.0, 0.5, 1.0)])
def test_grid_prior_is_a_distribution_uniform_for_alpha_one(alpha):
    counts = grid_counts(3, 0.05)
    p = np.exp(grid_log_prior(counts, alpha))
    np.testing.assert_allclose(p.sum(), 1.0, rtol=1e-10)
    if alpha == 1.0:
        np.testing.assert_allclose(p, 1 / len(p), rtol=1e-10)
    if alpha == 0.2:  # sparsity: a vertex is more probable than the centre
        centre = np.argmin(np.abs(counts - counts.mean(1, keepdims=True)).sum(1))
        vertex = np.flatnonzero(counts[:, 0] == 20)[0]
        assert p[vertex] > p[centre]


def _proposals(proposal, start, n, n_units, logdensity_fn):
    kernel = build_kernel(proposal, n_units)
    state = GridwalkState(jnp.asarray(start, jnp.int32), logdensity_fn(jnp.asarray(start)))
    keys = jax.random.split(jax.random.key(1), n)
    return jax.vmap(lambda k: kernel(k, state, logdensity_fn))(keys)


def test_neighbour_proposal_rejects_moves_off_the_simplex():
    """From a vertex only the 2 of 6 ordered pairs that take from the full module are valid."""
    flat = lambda counts: jnp.zeros(())  # noqa: E731
    new_state, info = _proposals("neighbour", [10, 0, 0], 30000, 10, flat)
    moved = np.asarray(info.is_accepted)
    assert abs(moved.mean() - 1 / 3) < 4 * math.sqrt(2 / 9 / len(moved))
    positions = np.asarray(new_state.position)
    np.testing.assert_array_equal(positions.sum(1), 10)
    assert positions.min() >= 0
    assert set(map(tuple, positions[moved])) == {(9, 1, 0), (9, 0, 1)}


def test_uniform_proposal_is_uniform_over_the_grid():
    flat = lambda counts: jnp.zeros(())  # noqa: E731
    new_state, info = _proposals("uniform", [2, 3, 5], 66 * 300, 10, flat)
    assert np.all(np.asarray(info.is_accepted))
    index = grid_index(np.asarray(new_state.position), 10)
    assert chisquare(np.bincount(index, minlength=66)).pvalue > 1e-3


def test_acceptance_is_the_posterior_ratio():
    table = jnp.log(jnp.array([0.1, 0.2, 0.3, 0.4, 0.5]))  # arbitrary, on a 2-module grid

    def logdensity(counts):
        return table[counts[0]]

    state = GridwalkState(jnp.array([3, 1]), table[3])
    kernel = build_kernel("neighbour")
    _, info = jax.vmap(lambda k: kernel(k, state, logdensity))(
        jax.random.split(jax.random.key(2), 8)
    )
    p = np.asarray(info.acceptance_rate)
    up = np.asarray(info.proposal.position)[:, 0] == 4
    np.testing.assert_allclose(p[up], 1.0)  # 0.5 / 0.4 > 1
    np.testing.assert_allclose(p[~up], 0.3 / 0.4, rtol=1e-6)


def _z_scores(dt, gp):
    """(mean over draws - exact expectation) / MCSE for a few test functions of w.

    The functions are the weights, their squares, and the indicators of the three most
    probable grid points.
    """
    w = dt["posterior"]["w"].values  # (chain, draw, N)
    grid, p = gp.grid, np.exp(gp.log_prob)
    functions = {}
    for n in range(grid.shape[1]):
        functions[f"w{n}"] = (w[..., n], grid[:, n])
        functions[f"w{n}^2"] = (w[..., n] ** 2, grid[:, n] ** 2)
    for i in np.argsort(gp.log_prob)[-3:]:
        at_point = np.all(np.isclose(w, grid[i]), axis=-1).astype(float)
        functions[f"at {grid[i]}"] = (at_point, np.eye(len(grid))[i])
    z = {}
    for name, (on_draws, on_grid) in functions.items():
        mcse = float(arviz_stats.mcse(xr.DataArray(on_draws, dims=("chain", "draw"))))
        z[name] = (on_draws.mean() - p @ on_grid) / mcse
    return z


@pytest.fixture(scope="module")
def small():
    return dataset(41, 60, [0.5, 0.3, 0.2], 10.0)


@pytest.mark.parametrize("proposal", ["uniform", "neighbour"])
def test_draws_match_the_enumerated_grid_posterior(small, proposal):
    F, actions = small
    gp = grid_posterior(F, actions, eta=10.0, delta=0.1, alpha=0.5)
    dt = run_gridwalk(
        F,
        actions,
        **gridwalk_arguments(
            eta=10.0,
            delta=0.1,
            alpha=0.5,
            proposal=proposal,
            draws=20000,
            warmup=500,
            chains=4,
            seed=3,
            log_likelihood=False,
            posterior_predictive=False,
        ),
    )
    z = _z_scores(dt, gp)
    assert max(abs(v) for v in z.values()) < 4, z
    # the same check rejects the posterior of the wrong prior (it has power)
    wrong = grid_posterior(F, actions, eta=10.0, delta=0.1, alpha=1.0)
    assert max(abs(v) for v in _z_scores(dt, wrong).values()) > 4


def test_uncached_chain_targets_the_same_posterior(small):
    F, actions = small
    gp = grid_posterior(F, actions, eta=10.0, delta=0.1, alpha=2.0)
    dt = run_gridwalk(
        F,
        actions,
        **gridwalk_arguments(
            eta=10.0,
            delta=0.1,
            alpha=2.0,
            cache=False,
            draws=4000,
            warmup=200,
            seed=4,
            log_likelihood=False,
            posterior_predictive=False,
        ),
    )
    assert dt.attrs["cache"] == 0
    z = _z_scores(dt, gp)
    assert max(abs(v) for v in z.values()) < 4, z


def test_factorised_chain_targets_the_factorised_grid_posterior(small):
    F, actions = small
    gp = grid_posterior(F, actions, eta=10.0, delta=0.1, factorised=True)
    dt = run_gridwalk(
        F,
        actions,
        **gridwalk_arguments(
            eta=10.0,
            delta=0.1,
            factorised=True,
            draws=10000,
            seed=5,
            log_likelihood=False,
            posterior_predictive=False,
        ),
    )
    assert max(abs(v) for v in _z_scores(dt, gp).values()) < 4
    joint = grid_posterior(F, actions, eta=10.0, delta=0.1)
    assert np.abs(joint.mean - gp.mean).max() > 0.01  # and that is a different posterior


def test_grid_posterior_is_normalised_likelihood_times_prior(small):
    F, actions = small
    gp = grid_posterior(F, actions, eta=10.0, delta=0.1, alpha=0.5)
    np.testing.assert_allclose(np.exp(gp.log_prob).sum(), 1.0, rtol=1e-9)
    logits = 10.0 * np.einsum("tna,gn->gta", F, gp.grid)
    ll = (logits[:, np.arange(len(actions)), actions] - np.log(np.exp(logits).sum(-1))).sum(1)
    unnormalised = ll + grid_log_prior(gp.counts, 0.5)
    expected = unnormalised - np.logaddexp.reduce(unnormalised)
    np.testing.assert_allclose(gp.log_prob, expected, atol=1e-4)


def test_same_seed_same_draws_and_seeds_differ(small):
    F, actions = small
    kw = dict(eta=10.0, delta=0.1, draws=200, log_likelihood=False, posterior_predictive=False)
    a = run_gridwalk(F, actions, **gridwalk_arguments(seed=7, **kw))["posterior"]["w"].values
    b = run_gridwalk(F, actions, **gridwalk_arguments(seed=7, **kw))["posterior"]["w"].values
    c = run_gridwalk(F, actions, **gridwalk_arguments(seed=8, **kw))["posterior"]["w"].values
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_gridwalk_needs_a_fixed_eta(small):
    F, actions = small
    with pytest.raises(InputError, match="fixed eta"):
        run_gridwalk(F, actions, **gridwalk_arguments(eta=None))
