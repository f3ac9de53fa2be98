"""NUTS: posterior recovery, agreement with the exact grid posterior and Gridwalk, reuse."""

import arviz_stats
import numpy as np
import pytest
from scipy.stats import chisquare

from bayes_modirl.inference import ETA_PRIOR, gridwalk_arguments, nuts, nuts_arguments
from bayes_modirl.inference.gridwalk import grid_posterior, run_gridwalk
from bayes_modirl.inference.nuts import run_nuts
from tests.inference.synthetic import NUTS_OPTIONS, dataset, padded

WEIGHTS = [(0.5, 0.3, 0.2), (0.7, 0.3, 0.0), (0.1, 0.3, 0.6)]
ETA = 20.0
QUICK = dict(NUTS_OPTIONS, log_likelihood=False, posterior_predictive=False)
PAD = 800  # eta-known fits are padded to this many steps and share one compilation


def _fit_known(data_seed, n_steps, w_true, eta=ETA, **kw):
    """Simulate ``n_steps`` with known eta, pad them to PAD steps and fit with NUTS."""
    F, actions = dataset(data_seed, n_steps, w_true, eta)
    F_pad, actions_pad, mask = padded(F, actions, PAD)
    return (
        F,
        actions,
        run_nuts(F_pad, actions_pad, **nuts_arguments(mask=mask, eta=eta, **{**QUICK, **kw})),
    )


def _z(dt, var, truth):
    """|posterior mean - truth| in units of sqrt(sd^2 + MCSE^2), per coordinate."""
    draws = dt["posterior"][var]
    mean = draws.mean(("chain", "draw")).values
    sd = draws.std(("chain", "draw")).values
    mcse = arviz_stats.mcse(dt, var_names=[var])[var].values
    return np.abs(mean - np.asarray(truth)) / np.sqrt(sd**2 + mcse**2)


def _healthy(dt):
    rhat = arviz_stats.rhat(dt, var_names=[v for v in ("w", "eta") if v in dt["posterior"]])
    assert max(float(rhat[v].max()) for v in rhat.data_vars) < 1.01
    assert int(dt["sample_stats"]["diverging"].sum()) == 0


@pytest.mark.parametrize("w_true", WEIGHTS)
def test_recovery_with_eta_known(w_true):
    _, _, dt = _fit_known(51, 400, w_true, seed=1)
    _healthy(dt)
    assert np.all(_z(dt, "w", w_true) < 3), _z(dt, "w", w_true)
    assert "eta" not in dt["posterior"]


@pytest.mark.parametrize("w_true", WEIGHTS)
def test_recovery_with_eta_free(w_true):
    F, actions = dataset(52, 1200, w_true, ETA)
    dt = run_nuts(F, actions, **nuts_arguments(seed=2, **QUICK))
    _healthy(dt)
    assert np.all(_z(dt, "w", w_true) < 3), _z(dt, "w", w_true)
    assert _z(dt, "eta", ETA) < 3
    assert np.all(_z(dt, "beta", ETA * np.asarray(w_true)) < 3)


def test_the_posterior_narrows_with_more_data():
    """Recovery is informative: sd shrinks about as 1/sqrt(T)."""
    sds = []
    for n_steps in (200, PAD):
        dt = _fit_known(53, n_steps, WEIGHTS[0], seed=3)[2]
        sds.append(dt["posterior"]["w"].std(("chain", "draw")).values)
    np.testing.assert_allclose(sds[1] / sds[0], 0.5, rtol=0.25)


@pytest.fixture(scope="module")
def fine_grid_case():
    return _fit_known(54, 300, (0.5, 0.3, 0.2), eta=10.0, seed=4)


def test_nuts_agrees_with_the_exact_posterior_on_a_fine_grid(fine_grid_case):
    F, actions, dt = fine_grid_case
    gp = grid_posterior(F, actions, eta=10.0, delta=0.01)
    post = dt["posterior"]["w"]
    mean, sd = post.mean(("chain", "draw")).values, post.std(("chain", "draw")).values
    mcse_mean = arviz_stats.mcse(dt, var_names=["w"])["w"].values
    mcse_sd = arviz_stats.mcse(dt, var_names=["w"], method="sd")["w"].values
    assert np.all(np.abs(mean - gp.mean) < 4 * mcse_mean), (mean, gp.mean, mcse_mean)
    assert np.all(np.abs(sd - gp.sd) < 4 * mcse_sd), (sd, gp.sd, mcse_sd)


def test_nuts_agrees_with_gridwalk_draws_on_a_fine_grid(fine_grid_case):
    F, actions, dt = fine_grid_case
    gw = run_gridwalk(
        F,
        actions,
        **gridwalk_arguments(
            eta=10.0,
            delta=0.01,
            draws=20000,
            warmup=1000,
            seed=5,
            log_likelihood=False,
            posterior_predictive=False,
        ),
    )
    means = [d["posterior"]["w"].mean(("chain", "draw")).values for d in (dt, gw)]
    mcse = [arviz_stats.mcse(d, var_names=["w"])["w"].values for d in (dt, gw)]
    assert np.all(np.abs(means[0] - means[1]) < 4 * np.hypot(*mcse)), (means, mcse)


def test_compiled_sampler_is_reused_for_new_data_of_the_same_shape():
    """New data, eta, alpha and number of real steps (padding) need no new compilation."""
    _fit_known(55, 200, WEIGHTS[0], seed=0)
    size = nuts._sample._cache_size()
    _, _, second = _fit_known(56, 300, WEIGHTS[1], eta=5.0, seed=1, alpha=0.5)
    assert nuts._sample._cache_size() == size
    assert second.attrs["eta"] == 5.0 and second["observed_data"]["action"].size == 300


def test_same_seed_same_draws():
    a, b, c = (
        _fit_known(57, 100, WEIGHTS[0], seed=s)[2]["posterior"]["w"].values for s in (9, 9, 10)
    )
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("cores", [1, 3])
def test_chains_in_threads_give_the_draws_of_sequential_chains(monkeypatch, cores):
    """Chain c's draws depend on the seed and c only, not on how chains share out over cores."""
    monkeypatch.setattr(nuts, "available_cores", lambda: cores)
    par = _fit_known(59, 120, WEIGHTS[1], seed=4, chain_method="parallel")[2]
    seq = _fit_known(59, 120, WEIGHTS[1], seed=4, chain_method="sequential")[2]
    for group, name in (("posterior", "w"), ("sample_stats", "n_steps")):
        np.testing.assert_array_equal(par[group][name].values, seq[group][name].values)
    assert par.attrs["chain_method"] == "parallel"
    assert par.attrs["threads"] == min(cores, par["posterior"].sizes["chain"])
    assert seq.attrs["threads"] == 1


def test_chains_of_large_data_stay_in_the_calling_thread(monkeypatch):
    """Above THREADS_MAX_BYTES per row array, "parallel" runs the chains in one thread."""
    monkeypatch.setattr(nuts, "available_cores", lambda: 2)
    monkeypatch.setattr(nuts, "THREADS_MAX_BYTES", 100)
    dt = _fit_known(59, 120, WEIGHTS[1], seed=4, chain_method="parallel")[2]
    assert dt.attrs["threads"] == 1


@pytest.mark.slow
def test_vectorized_chains_sample_the_same_posterior():
    seq = _fit_known(58, 400, WEIGHTS[0], seed=6)[2]
    vec = _fit_known(58, 400, WEIGHTS[0], seed=6, chain_method="vectorized")[2]
    means = [d["posterior"]["w"].mean(("chain", "draw")).values for d in (seq, vec)]
    mcse = [arviz_stats.mcse(d, var_names=["w"])["w"].values for d in (seq, vec)]
    assert np.all(np.abs(means[0] - means[1]) < 4 * np.hypot(*mcse))


@pytest.mark.slow
def test_factorised_nuts_agrees_with_the_factorised_grid_posterior():
    F, actions = dataset(60, 300, (0.5, 0.3, 0.2), 10.0)
    dt = run_nuts(F, actions, **nuts_arguments(eta=10.0, seed=7, factorised=True, **QUICK))
    gp = grid_posterior(F, actions, eta=10.0, delta=0.01, factorised=True)
    mean = dt["posterior"]["w"].mean(("chain", "draw")).values
    mcse = arviz_stats.mcse(dt, var_names=["w"])["w"].values
    assert np.all(np.abs(mean - gp.mean) < 4 * mcse), (mean, gp.mean, mcse)


@pytest.mark.slow
@pytest.mark.parametrize("eta_free", [False, True])
def test_simulation_based_calibration(eta_free):
    """Ranks of the truth among posterior draws are uniform (Talts et al. 2018).

    Weights (and, when free, eta) are drawn from the model's prior, actions simulated, and
    the rank of each true value among 99 thinned draws of one chain recorded.
    """
    rng = np.random.default_rng(59 + eta_free)
    n_reps, n_kept, thin = 400, 99, 4
    ranks = []
    for rep in range(n_reps):
        w_true = rng.dirichlet(np.ones(3))
        eta = float(rng.lognormal(*ETA_PRIOR)) if eta_free else 8.0
        F, actions = dataset(1000 + rep, 60, w_true, eta)
        dt = run_nuts(
            F,
            actions,
            **nuts_arguments(
                eta=None if eta_free else eta,
                seed=rep,
                draws=n_kept * thin,
                warmup=300,
                chains=1,
                log_likelihood=False,
                posterior_predictive=False,
            ),
        )
        post = dt["posterior"]
        draws = post["w"].values[0, ::thin]  # (n_kept, N), thinned to nearly independent
        rank = list((draws < w_true).sum(axis=0))
        if eta_free:
            rank.append(int((post["eta"].values[0, ::thin] < eta).sum()))
        ranks.append(rank)
    ranks = np.array(ranks)  # (reps, parameters), each uniform on 0..n_kept
    for column in ranks.T:
        counts = np.bincount(column * 10 // (n_kept + 1), minlength=10)
        assert chisquare(counts).pvalue > 1e-3, counts


def test_dense_mass_samples_the_same_posterior_in_fewer_steps():
    F, actions = dataset(61, 1200, WEIGHTS[0], ETA)
    diag, dense = (
        run_nuts(F, actions, **nuts_arguments(seed=8, dense_mass=d, **QUICK)) for d in (False, True)
    )
    _healthy(dense)
    assert dense.attrs["dense_mass"] == 1
    for var in ("w", "eta"):
        means = [d["posterior"][var].mean(("chain", "draw")).values for d in (diag, dense)]
        mcse = [arviz_stats.mcse(d, var_names=[var])[var].values for d in (diag, dense)]
        assert np.all(np.abs(means[0] - means[1]) < 4 * np.hypot(*mcse)), (var, means, mcse)
    steps = [float(d["sample_stats"]["n_steps"].mean()) for d in (diag, dense)]
    assert steps[1] < steps[0], steps
