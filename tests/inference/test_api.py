"""fit_arrays: one entry point, the per-fit JSON summary, and clear errors for bad input."""

import dataclasses
import json

import arviz_stats
import numpy as np
import pytest
import scipy.stats

from bayes_modirl.errors import InputError
from bayes_modirl.inference import METHODS, fit_arrays, fit_mle, summarize
from tests.inference.synthetic import NUTS_OPTIONS, dataset

OPTIONS = {
    "nuts": NUTS_OPTIONS,
    "gridwalk": {"draws": 1000},
    "mle": {},
    "paper-ml": {},
    "paper-rml": {},
}


@pytest.fixture(scope="module")
def data():
    return dataset(71, 1200, (0.6, 0.25, 0.15), 20.0)


def _check_schema(summary, n_modules, eta_free):
    assert set(summary) == {
        "n_steps",
        "weights",
        "eta",
        "beta",
        "action_bias",
        "gamma",
        "fit_quality",
        "diagnostics",
    }
    assert set(summary["weights"]) == {"mean", "sd", "hdi_low", "hdi_high"}
    assert all(len(v) == n_modules for v in summary["weights"].values())
    assert len(summary["beta"]) == n_modules
    assert set(summary["diagnostics"]) == {
        "r_hat_max",
        "ess_bulk_min",
        "ess_tail_min",
        "divergences",
        "warnings",
    }
    assert (summary["eta"] is None) == (not eta_free)
    json.dumps(summary, allow_nan=False)  # strict JSON: no NaN


@pytest.fixture(scope="module")
def fits(data):
    """One fit per method, made on first use and shared by the tests of this module."""
    F, actions = data
    done = {}

    def get(method):
        if method not in done:
            eta = None if method in ("nuts", "mle") else 20.0
            done[method] = fit_arrays(F, actions, method=method, eta=eta, seed=3, **OPTIONS[method])
        return done[method]

    return get


@pytest.fixture(params=METHODS)
def result(request, fits):
    return fits(request.param)


@pytest.fixture(params=["nuts", "gridwalk"])
def posterior_result(request, fits):
    return fits(request.param)


def test_every_method_fits_and_summarises(data, result, tmp_path):
    _, actions = data
    method = result.method
    eta = None if method in ("nuts", "mle") else 20.0
    assert result.seconds > 0
    assert result.modules == ("target", "obstacle", "walkway")
    _check_schema(result.summary, 3, eta_free=eta is None)
    assert result.summary["n_steps"] == len(actions)
    w = np.array(result.summary["weights"]["mean"])
    np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-5)
    assert np.all(np.abs(w - (0.6, 0.25, 0.15)) < 0.1)  # all estimators land near the truth
    assert (result.point is None) == (method in ("nuts", "gridwalk"))
    assert result.datatree.attrs["method"] == method
    result.datatree.to_netcdf(tmp_path / "fit.nc", engine="h5netcdf")


def test_posterior_summary_numbers(posterior_result):
    result = posterior_result
    dt = result.datatree
    summary = summarize(dt, ci_prob=0.89)
    assert result.summary == summarize(dt)  # the default interval is the 94% HDI
    post = dt["posterior"]
    np.testing.assert_allclose(summary["weights"]["mean"], post["w"].mean(("chain", "draw")))
    np.testing.assert_allclose(summary["weights"]["sd"], post["w"].std(("chain", "draw")))
    hdi = arviz_stats.hdi(dt, prob=0.89, var_names=["w"])["w"]
    np.testing.assert_allclose(summary["weights"]["hdi_low"], hdi.sel(ci_bound="lower"))
    np.testing.assert_allclose(summary["weights"]["hdi_high"], hdi.sel(ci_bound="upper"))
    np.testing.assert_allclose(summary["beta"], post["beta"].mean(("chain", "draw")), rtol=1e-6)
    parameters = ["w", "eta"] if "eta" in post else ["w"]
    rhat = arviz_stats.rhat(dt, var_names=parameters)
    ess = arviz_stats.ess(dt, var_names=parameters, method="bulk")
    diagnostics = summary["diagnostics"]
    assert diagnostics["r_hat_max"] == pytest.approx(max(float(rhat[v].max()) for v in parameters))
    assert diagnostics["ess_bulk_min"] == pytest.approx(
        min(float(ess[v].min()) for v in parameters)
    )
    if result.method == "nuts":
        np.testing.assert_allclose(summary["eta"]["mean"], float(post["eta"].mean()), rtol=1e-6)
        assert diagnostics["divergences"] == int(dt["sample_stats"]["diverging"].sum())
        assert np.all(np.array(summary["weights"]["hdi_low"]) < summary["weights"]["mean"])
    else:
        assert summary["eta"] is None and diagnostics["divergences"] is None


def test_point_summary_is_the_estimate_with_a_wald_interval(data):
    F, actions = data
    result = fit_arrays(F, actions, method="mle")
    result = dataclasses.replace(result, summary=summarize(result.datatree, ci_prob=0.9))
    est = fit_mle(F, actions)
    weights = result.summary["weights"]
    np.testing.assert_allclose(weights["mean"], est.w, rtol=1e-9)
    np.testing.assert_allclose(weights["sd"], est.w_sd, rtol=1e-9)
    z = scipy.stats.norm.ppf(0.95)
    np.testing.assert_allclose(weights["hdi_high"], np.clip(est.w + z * est.w_sd, 0, 1))
    assert result.summary["eta"] == {
        "mean": pytest.approx(est.eta),
        "sd": pytest.approx(est.eta_sd),
    }
    assert result.summary["diagnostics"] == {
        "r_hat_max": None,
        "ess_bulk_min": None,
        "ess_tail_min": None,
        "divergences": None,
        "warnings": [],
    }


def test_paper_estimators_report_no_spread(data):
    F, actions = data
    summary = fit_arrays(F, actions, method="paper-ml", eta=20.0).summary
    assert summary["weights"]["sd"] == [None, None, None]


def test_modules_label_the_fit(data):
    F, actions = data
    result = fit_arrays(F, actions, method="mle", eta=20.0, modules=("a", "b", "c"))
    assert result.modules == ("a", "b", "c")
    assert list(result.datatree["point_estimate"]["module"].values) == ["a", "b", "c"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "bogus"}, "method must be one of"),
        ({"method": "gridwalk"}, "fixed eta"),
        ({"method": "paper-rml"}, "fixed eta"),
        ({"method": "paper-ml", "eta": 5.0, "alpha": 0.5}, "alpha must be 1"),
        ({"method": "mle", "alpha": 0.5}, "alpha >= 1"),
        ({"method": "mle", "eta": -1.0}, "eta must be a positive"),
        ({"method": "mle", "alpha": (1.0, 2.0)}, "alpha must be a number or 3 numbers"),
        ({"method": "mle", "modules": ("a", "a", "b")}, "distinct"),
        ({"method": "gridwalk", "eta": 5.0, "delta": 0.3}, "1/delta must be an integer"),
    ],
)
def test_bad_arguments_raise_input_errors(data, kwargs, match):
    F, actions = data
    with pytest.raises(InputError, match=match):
        fit_arrays(F, actions, **kwargs)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda F, a: (F[0], a), r"F must have shape \(T, N, A\)"),
        (lambda F, a: (F, a[:-1]), "actions must have shape"),
        (lambda F, a: (F, np.where(np.arange(len(a)) == 7, 5, a)), r"actions must lie in \[0, 5\)"),
        (lambda F, a: (F, a + 0.5), "actions must be integers"),
        (lambda F, a: (np.where(np.isclose(F, F.max()), np.nan, F), a), "non-finite"),
    ],
)
def test_bad_arrays_raise_input_errors(data, change, match):
    F, actions = change(*data)
    with pytest.raises(InputError, match=match):
        fit_arrays(F, actions, method="mle", eta=5.0)


def test_bad_mask_raises(data):
    F, actions = data
    with pytest.raises(InputError, match="mask must be boolean"):
        fit_arrays(F, actions, method="mle", eta=5.0, mask=np.ones(len(actions)))
    with pytest.raises(InputError, match="excludes every step"):
        fit_arrays(F, actions, method="mle", eta=5.0, mask=np.zeros(len(actions), bool))
