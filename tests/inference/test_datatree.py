"""The DataTree that NUTS and Gridwalk return: groups, dims, pointwise log-likelihood,
posterior predictive, attributes, and saving to NetCDF."""

import json

import arviz_stats
import numpy as np
import pytest
import xarray as xr

from bayes_modirl.inference import (
    gridwalk_arguments,
    nuts_arguments,
    pointwise_log_likelihood,
    run_gridwalk,
    run_nuts,
)
from tests.inference.synthetic import NUTS_OPTIONS, dataset

MODULES = ("goal", "hazard", "path")


@pytest.fixture(scope="module")
def data():
    F, actions = dataset(61, 1200, (0.5, 0.3, 0.2), 20.0)
    mask = np.ones(len(actions), dtype=bool)
    mask[1100:] = False  # padding at the end
    actions[1100:] = 99  # padded steps may hold anything
    return F, actions, mask


@pytest.fixture(scope="module", params=["nuts", "gridwalk"])
def fit(request, data):
    F, actions, mask = data
    if request.param == "nuts":
        dt = run_nuts(
            F, actions, **nuts_arguments(mask=mask, modules=MODULES, seed=11, **NUTS_OPTIONS)
        )
    else:
        dt = run_gridwalk(
            F,
            actions,
            **gridwalk_arguments(
                mask=mask, modules=MODULES, eta=20.0, delta=0.05, draws=1000, seed=12
            ),
        )
    return request.param, dt


def test_groups_dims_and_coords(fit, data):
    method, dt = fit
    F, actions, mask = data
    groups = {"posterior", "sample_stats", "log_likelihood", "posterior_predictive"}
    assert groups | {"observed_data", "constant_data"} <= set(dt.children)
    post = dt["posterior"]
    assert post["w"].dims == ("chain", "draw", "module")
    assert post["beta"].dims == ("chain", "draw", "module")
    assert tuple(post["module"].values) == MODULES
    np.testing.assert_allclose(post["w"].sum("module"), 1.0, rtol=1e-5)
    steps = np.flatnonzero(mask)
    for group in ("log_likelihood", "posterior_predictive", "observed_data"):
        np.testing.assert_array_equal(dt[group]["step"].values, steps)
    np.testing.assert_array_equal(dt["observed_data"]["action"].values, actions[mask])
    np.testing.assert_array_equal(dt["constant_data"]["F"].values, F[mask])
    if method == "nuts":
        assert post["eta"].dims == ("chain", "draw")
        np.testing.assert_allclose(post["beta"], post["w"] * post["eta"], rtol=1e-5)
        assert {"diverging", "acceptance_rate", "step_size", "tree_depth"} <= set(
            dt["sample_stats"].data_vars
        )
    else:
        assert "eta" not in post
        assert float(dt["constant_data"]["eta"]) == 20.0
        assert {"acceptance_rate", "lp"} <= set(dt["sample_stats"].data_vars)


def test_log_likelihood_is_pointwise_at_the_draws(fit, data):
    _, dt = fit
    F, actions, mask = data
    post = dt["posterior"]
    rng = np.random.default_rng(0)
    for chain, draw in zip(rng.integers(0, 4, 5), rng.integers(0, 1000, 5), strict=True):
        w = post["w"].values[chain, draw]
        eta = float(post["eta"].values[chain, draw]) if "eta" in post else 20.0
        expected = np.asarray(pointwise_log_likelihood(F, np.where(mask, actions, 0), w, eta))
        got = dt["log_likelihood"]["action"].values[chain, draw]
        # float32 rounding of logits of size eta * max|F|
        atol = 8 * np.finfo(np.float32).eps * eta * np.abs(F).max()
        np.testing.assert_allclose(got, expected[mask], rtol=0, atol=atol)


def test_posterior_predictive_comes_from_the_model(fit, data):
    """Predicted actions hit the observed one as often as the model says they should."""
    _, dt = fit
    pred = dt["posterior_predictive"]["action"].values
    observed = dt["observed_data"]["action"].values
    assert pred.min() >= 0 and pred.max() < 5
    hits = (pred == observed).mean(axis=-1).ravel()  # per draw
    expected = np.exp(dt["log_likelihood"]["action"].values).mean(axis=-1).ravel()
    se = np.sqrt(np.mean(expected * (1 - expected)) / observed.size / hits.size)
    assert abs(hits.mean() - expected.mean()) < 4 * se


def test_attributes_are_json_and_the_tree_saves_to_netcdf(fit, tmp_path):
    method, dt = fit
    attrs = json.loads(json.dumps(dt.attrs))
    assert attrs["method"] == method
    assert attrs["modules"] == list(MODULES)
    assert attrs["eta"] == ("free" if method == "nuts" else 20.0)
    for key in ("alpha", "seed", "draws", "chains", "jax_version", "numpyro_version"):
        assert key in attrs
    path = tmp_path / "fit.nc"
    dt.to_netcdf(path, engine="h5netcdf")
    back = xr.open_datatree(path, engine="h5netcdf")
    xr.testing.assert_allclose(back["posterior"].dataset, dt["posterior"].dataset)
    assert back.attrs["method"] == method


def test_arviz_diagnostics_run(fit):
    _, dt = fit
    assert float(arviz_stats.rhat(dt, var_names=["w"])["w"].max()) < 1.05
    assert float(arviz_stats.ess(dt, var_names=["w"])["w"].min()) > 50
    loo = arviz_stats.loo(dt)
    assert np.isfinite(loo.elpd)
