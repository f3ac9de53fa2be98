"""Q-tables as splines in γ: accuracy against exact value iteration, derivatives, cache."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.inference.gamma_splines import q_at_gamma
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.mdp import value_iteration
from bayes_modirl.world.qgamma import gamma_qtables
from bayes_modirl.world.qtables import load_qtables, module_mdps


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    return gamma_qtables(cache_dir=tmp_path_factory.mktemp("qgamma"))


def test_off_grid_error_below_one_percent_of_the_value_range(tables):
    mdps = module_mdps(WorldConfig())
    knots = tables.gammas
    off_grid = np.concatenate([(knots[:-1] + knots[1:]) / 2, [0.731, 0.987]])
    for gamma in off_grid:
        q = tables.interpolate(gamma)
        for n, mdp in enumerate(mdps):
            exact = value_iteration(dataclasses.replace(mdp, gamma=float(gamma)))
            error = np.abs(q[n, : exact.shape[0]] - exact).max()
            assert error < 0.01 * np.ptp(exact), (mdp.name, gamma, error / np.ptp(exact))


def test_grid_points_reproduce_the_cached_qtables_of_that_gamma(tables):
    cfg = WorldConfig().with_gamma(float(tables.gammas[5]))
    np.testing.assert_allclose(
        tables.interpolate(tables.gammas[5]), load_qtables(cfg).values, atol=1e-8
    )


def test_derivative_matches_finite_differences(tables):
    knots, coefficients = (jnp.asarray(x) for x in tables.spline_arrays())
    gamma = jnp.array([0.63, 0.91, 0.77])

    def total(g):
        return q_at_gamma(coefficients, knots, g).sum(axis=(1, 2))

    with jax.enable_x64(True):
        knots64, coef64 = (jnp.asarray(x, jnp.float64) for x in tables.spline_arrays())
        jac = jax.jacobian(lambda g: q_at_gamma(coef64, knots64, g).sum(axis=(1, 2)))(
            jnp.asarray(gamma, jnp.float64)
        )
        h = 1e-6
        for n in range(3):
            e = np.zeros(3)
            e[n] = h
            up = tables.interpolate(np.asarray(gamma) + e).sum(axis=(1, 2))
            down = tables.interpolate(np.asarray(gamma) - e).sum(axis=(1, 2))
            np.testing.assert_allclose(jac[:, n], (up - down) / (2 * h), rtol=1e-4, atol=1e-3)
    assert np.all(np.isfinite(np.asarray(jax.grad(lambda g: total(g).sum())(gamma))))


def test_cache_reads_back_the_same_tables(tables, tmp_path):
    first = gamma_qtables(cache_dir=tmp_path)
    again = gamma_qtables(cache_dir=tmp_path)
    assert list(tmp_path.glob("qgamma-*.npz"))
    np.testing.assert_array_equal(first.coefficients, again.coefficients)
    np.testing.assert_allclose(first.values, tables.values)


def test_gamma_outside_the_grid_is_refused(tables):
    with pytest.raises(InputError, match="grid"):
        tables.interpolate(0.995)
