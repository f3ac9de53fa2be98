"""NUTS with free discount factors: recovery, collapsed data, the DataTree, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.inference import FreeGamma, fit_arrays, nuts_arguments
from bayes_modirl.inference.nuts import run_nuts
from bayes_modirl.world.qgamma import gamma_qtables

GAMMA = np.array([0.6, 0.95, 0.8])
W = np.array([0.5, 0.3, 0.2])
ETA = 30.0


@pytest.fixture(scope="module")
def tables():
    return gamma_qtables()


def _simulate(tables, T, seed, n_distinct=None):
    """Random module states and softmax actions under the true γ, w and η."""
    rng = np.random.default_rng(seed)
    if n_distinct is None:
        states = rng.integers(0, 121, (T, 3))
    else:
        states = rng.integers(0, 121, (n_distinct, 3))[rng.integers(0, n_distinct, T)]
    F = tables.interpolate(GAMMA)[np.arange(3)[None], states]
    logits = ETA * np.einsum("tna,n->ta", F, W)
    p = np.exp(logits - logits.max(axis=1, keepdims=True))
    p /= p.sum(axis=1, keepdims=True)
    actions = (p.cumsum(axis=1) > rng.random((T, 1))).argmax(axis=1)
    return states, actions


@pytest.fixture(scope="module")
def fit(tables):
    states, actions = _simulate(tables, 1200, 0)
    return run_nuts(
        None,
        actions,
        **nuts_arguments(eta=ETA, gamma_tables=tables, states=states, draws=300, warmup=300),
    )


def test_recovers_weights_and_gamma_within_posterior_sd(fit):
    post = fit["posterior"].dataset
    for name, truth in (("w", W), ("gamma", GAMMA)):
        mean = post[name].mean(("chain", "draw")).values
        sd = post[name].std(("chain", "draw")).values
        assert np.all(np.abs(mean - truth) < 4 * sd + 0.01), (name, mean, sd)


def test_datatree_has_gamma_states_and_pointwise_log_likelihood(fit):
    post = fit["posterior"].dataset
    assert post["gamma"].dims == ("chain", "draw", "module")
    assert fit.attrs["gamma"] == "free"
    const = fit["constant_data"].dataset
    assert const["states"].dims == ("step", "module")
    ll = fit["log_likelihood"].dataset["action"]
    assert ll.shape == (4, 300, 1200)
    assert np.all(np.asarray(ll) < 0)


def test_collapsed_states_give_the_same_log_density(tables):
    """Collapsing on the state tuples is exact: the pointwise log-likelihood agrees."""
    states, actions = _simulate(tables, 3000, 1, n_distinct=40)
    kwargs = dict(eta=ETA, gamma_tables=tables, states=states, draws=20, warmup=50, chains=1)
    rows = run_nuts(None, actions, **nuts_arguments(collapse=True, **kwargs))
    steps = run_nuts(None, actions, **nuts_arguments(collapse=False, **kwargs))
    assert rows.attrs["collapsed"] == 1 and rows.attrs["n_rows"] <= 40 * 5
    assert steps.attrs["collapsed"] == 0
    # the same draws scored both ways: the sum of the pointwise log-likelihoods is exact
    g = rows["posterior"].dataset["gamma"].values[0, 0]
    w = rows["posterior"].dataset["w"].values[0, 0]
    F = tables.interpolate(g)[np.arange(3)[None], states]
    logits = ETA * np.einsum("tna,n->ta", F, w)
    logp = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
    direct = logp[np.arange(len(actions)), actions].sum()
    pointwise = rows["log_likelihood"].dataset["action"].values[0, 0].sum()
    assert pointwise == pytest.approx(direct, rel=1e-4)


def test_fixed_gamma_methods_refuse_a_free_gamma(tables):
    states, actions = _simulate(tables, 50, 2)
    F = tables.interpolate(0.9)[np.arange(3)[None], states]
    with pytest.raises(InputError, match="fixed-gamma method"):
        fit_arrays(F, actions, method="gridwalk", eta=ETA, gamma=FreeGamma(tables, states))
    with pytest.raises(InputError, match="states"):
        run_nuts(None, actions, **nuts_arguments(eta=ETA, gamma_tables=tables))
