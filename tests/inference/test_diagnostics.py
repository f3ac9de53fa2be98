"""Sampler trouble is surfaced: divergences, R-hat > 1.01 and low bulk/tail ESS each give a
warning that says what to do, in the summary and as a SamplerWarning."""

import warnings

import arviz_stats
import numpy as np
import pytest
from arviz_base import from_dict

from bayes_modirl.inference import SamplerWarning, fit_arrays, sampler_diagnostics, summarize
from bayes_modirl.inference.diagnostics import ESS_PER_CHAIN_MIN, RHAT_MAX, sampler_problems
from tests.inference.synthetic import dataset

MODULES = ["target", "obstacle", "walkway"]


def _tree(w, eta=None, diverging=None, n_steps=10):
    """A fit-shaped DataTree from draws ``w`` (C, D, 3)."""
    post = {"w": w, "beta": 10.0 * w}
    if eta is not None:
        post["eta"] = eta
    data = {"posterior": post, "observed_data": {"action": np.zeros(n_steps, int)}}
    if diverging is not None:
        data["sample_stats"] = {"diverging": diverging}
    return from_dict(
        data,
        coords={"module": MODULES},
        dims={"w": ["module"], "beta": ["module"], "action": ["step"]},
    )


def _healthy_draws(rng, chains=4, draws=1000):
    return rng.dirichlet([8.0, 5.0, 3.0], size=(chains, draws))


def _ar1(rng, phi, shape):
    x = np.zeros(shape)
    noise = rng.standard_normal(shape)
    for t in range(1, shape[1]):
        x[:, t] = phi * x[:, t - 1] + np.sqrt(1 - phi**2) * noise[:, t]
    return x


def test_healthy_draws_raise_nothing():
    rng = np.random.default_rng(0)
    dt = _tree(_healthy_draws(rng), diverging=np.zeros((4, 1000), bool))
    diagnostics = sampler_diagnostics(dt, ["w"])
    assert diagnostics["r_hat_max"] < RHAT_MAX
    assert diagnostics["ess_bulk_min"] > 400 and diagnostics["ess_tail_min"] > 400
    assert diagnostics["divergences"] == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", SamplerWarning)
        assert summarize(dt)["diagnostics"]["warnings"] == []


def test_diagnostics_are_arviz_numbers():
    rng = np.random.default_rng(1)
    dt = _tree(_healthy_draws(rng), eta=rng.lognormal(2.0, 0.1, size=(4, 1000)))
    d = sampler_diagnostics(dt, ["w", "eta"])
    rhat = arviz_stats.rhat(dt, var_names=["w", "eta"])
    tail = arviz_stats.ess(dt, var_names=["w", "eta"], method="tail", prob=0.9)
    assert d["r_hat_max"] == pytest.approx(max(float(rhat[v].max()) for v in ("w", "eta")))
    assert d["ess_tail_min"] == pytest.approx(min(float(tail[v].min()) for v in ("w", "eta")))
    assert d["n_chains"] == 4 and d["n_draws"] == 1000


def test_divergences_warn_with_a_remedy():
    rng = np.random.default_rng(2)
    diverging = np.zeros((4, 1000), bool)
    diverging[1, [10, 500, 900]] = True
    dt = _tree(
        _healthy_draws(rng), eta=rng.lognormal(2.0, 0.1, size=(4, 1000)), diverging=diverging
    )
    with pytest.warns(SamplerWarning, match="3 divergent transitions") as record:
        problems = summarize(dt)["diagnostics"]["warnings"]
    (message,) = problems
    assert "target_accept" in message and "reparametrise" in message and "fix eta" in message
    assert len(record) == 1


def test_chains_that_disagree_give_an_rhat_warning():
    """One chain stuck elsewhere: R-hat says so (and ESS, which counts the disagreement too)."""
    rng = np.random.default_rng(3)
    w = _healthy_draws(rng, draws=1000)
    w[0] = rng.dirichlet([5.0, 5.0, 6.0], size=1000)
    d = sampler_diagnostics(_tree(w), ["w"])
    assert d["r_hat_max"] > RHAT_MAX
    problems = sampler_problems(d)
    assert problems[0].startswith(f"R-hat {d['r_hat_max']:.3f} > 1.01")
    assert "--warmup, --draws" in problems[0]
    assert d["worst"]["r_hat_max"] in {f"w[{m}]" for m in MODULES}
    assert d["worst"]["r_hat_max"] in problems[0]


def test_autocorrelated_draws_give_ess_warnings():
    rng = np.random.default_rng(4)
    z = _ar1(rng, 0.99, (4, 4000, 3))
    w = np.exp(0.3 * z) / np.exp(0.3 * z).sum(axis=-1, keepdims=True)
    d = sampler_diagnostics(_tree(w), ["w"])
    threshold = ESS_PER_CHAIN_MIN * 4
    assert d["ess_bulk_min"] < threshold and d["ess_tail_min"] < threshold
    problems = sampler_problems(d)
    bulk = [p for p in problems if p.startswith("bulk ESS")]
    tail = [p for p in problems if p.startswith("tail ESS")]
    assert len(bulk) == len(tail) == 1
    assert "< 400 (100 per chain)" in bulk[0] and "--draws" in bulk[0]
    assert "interval ends" in tail[0]


HEALTHY = {
    "r_hat_max": 1.002,
    "ess_bulk_min": 1500.0,
    "ess_tail_min": 1400.0,
    "divergences": 0,
    "n_chains": 4,
    "n_draws": 1000,
    "worst": {"r_hat_max": "w[target]", "ess_bulk_min": "eta", "ess_tail_min": "w[obstacle]"},
}


@pytest.mark.parametrize(
    ("change", "start", "remedy"),
    [
        ({"divergences": 2}, "2 divergent transitions", "target_accept"),
        ({"r_hat_max": 1.05}, "R-hat 1.050 > 1.01 for w[target]", "--warmup"),
        ({"ess_bulk_min": 120.0}, "bulk ESS 120 < 400 (100 per chain) for eta", "--draws"),
        ({"ess_tail_min": 90.0}, "tail ESS 90 < 400 (100 per chain) for w[obstacle]", "--draws"),
        ({"ess_bulk_min": 90.0, "n_chains": 1}, "bulk ESS 90 < 100", "--draws"),
    ],
)
def test_each_problem_alone(change, start, remedy):
    assert sampler_problems(HEALTHY) == []
    (message,) = sampler_problems({**HEALTHY, **change}, eta_free=True)
    assert message.startswith(start) and remedy in message and "fix eta" in message
    assert sampler_problems({**HEALTHY, "divergences": None, "r_hat_max": None}) == []


def test_a_short_nuts_run_is_flagged():
    """Tiny chains with a far too large step size: divergences, R-hat and ESS all fail."""
    F, actions = dataset(91, 60, (0.5, 0.3, 0.2), 20.0)
    with pytest.warns(SamplerWarning) as record:
        res = fit_arrays(
            F, actions, method="nuts", draws=30, warmup=30, chains=2, target_accept=0.3, seed=0
        )
    problems = res.summary["diagnostics"]["warnings"]
    assert any("divergent" in p for p in problems)
    assert any(p.startswith("a chain never moved") for p in problems)  # R-hat undefined
    assert any(p.startswith("bulk ESS") for p in problems)
    assert any(p.startswith("tail ESS") for p in problems)
    assert "sampler trouble" in str(record[0].message)
    d = res.summary["diagnostics"]
    assert d["divergences"] > 0 and d["ess_tail_min"] < 200


def test_stuck_chains_are_flagged_but_a_point_mass_is_not():
    rng = np.random.default_rng(6)
    w = _healthy_draws(rng, chains=2, draws=500)
    w[1] = w[1, :1]  # the second chain never moves
    problems = sampler_problems(sampler_diagnostics(_tree(w), ["w"]))
    assert problems[0].startswith("a chain never moved for w[target]")
    point = np.broadcast_to([0.5, 0.25, 0.25], (2, 500, 3)).copy()  # e.g. one grid point
    d = sampler_diagnostics(_tree(point), ["w"])
    assert d["stuck"] is None and sampler_problems(d) == []


def test_warn_false_stays_quiet():
    rng = np.random.default_rng(5)
    diverging = np.ones((4, 1000), bool)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SamplerWarning)
        out = summarize(_tree(_healthy_draws(rng), diverging=diverging), warn=False)
    assert "4000 divergent" in out["diagnostics"]["warnings"][0]
