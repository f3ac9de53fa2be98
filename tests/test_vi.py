"""Variational inference (:mod:`bayes_modirl.inference.vi`): exact answers, the k-hat check."""

import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import pytest

from bayes_modirl.inference.vi import KHAT_NOTE, KHAT_WARN, sample_vi, vi_problems

N_POINTS, PRIOR_SD, NOISE_SD = 50, 10.0, 1.0


def normal_model(y):
    """``mu ~ N(0, 10)``, ``y_i ~ N(mu, 1)``: a Gaussian posterior known in closed form."""
    mu = numpyro.sample("mu", dist.Normal(0.0, PRIOR_SD))
    numpyro.deterministic("mu2", 2.0 * mu)
    with numpyro.plate("data", len(y)):
        numpyro.sample("y", dist.Normal(mu, NOISE_SD), obs=y)


def funnel():
    """Neal's funnel: the scale of ``x`` is ``exp(v / 2)``; no Gaussian fits it."""
    v = numpyro.sample("v", dist.Normal(0.0, 3.0))
    numpyro.sample("x", dist.Normal(0.0, jnp.exp(v / 2)).expand([4]).to_event(1))


def constrained_model(y):
    """Sites on a half-line, a simplex and a zero-sum subspace (three transforms)."""
    s = numpyro.sample("s", dist.HalfNormal(2.0))
    w = numpyro.sample("w", dist.Dirichlet(np.ones(3)))
    z = numpyro.sample("z", dist.ZeroSumNormal(1.0, event_shape=(3,)))
    numpyro.sample("y", dist.Normal(w[0] + z[1], s), obs=y)


@pytest.fixture(scope="module")
def data():
    return np.random.default_rng(0).normal(1.5, NOISE_SD, N_POINTS)


@pytest.fixture(scope="module")
def exact(data):
    precision = 1 / PRIOR_SD**2 + N_POINTS / NOISE_SD**2
    return data.sum() / NOISE_SD**2 / precision, precision**-0.5


@pytest.mark.parametrize("guide", ["lowrank", "meanfield"])
def test_conjugate_normal_matches_the_exact_posterior(guide, data, exact):
    draws = 1000
    samples, info = sample_vi(normal_model, (data,), draws=draws, steps=2000, guide=guide)
    mean, sd = exact
    assert set(samples) == {"mu", "mu2"}  # the latent and the deterministic, not the data
    assert samples["mu"].shape == (1, draws) and samples["mu2"].shape == (1, draws)
    np.testing.assert_allclose(samples["mu2"], 2 * samples["mu"], rtol=1e-6)
    x = samples["mu"].ravel()
    # Monte Carlo error of the draws (3 standard errors) plus the optimiser's: a one-particle
    # stochastic ELBO leaves the guide's mean and log-scale off by up to ~0.15 posterior sd
    # (measured over ten seeds: mean within 0.16 sd, sd within 12 %)
    assert abs(x.mean() - mean) < 3 * sd / np.sqrt(draws) + 0.25 * sd
    assert abs(x.std() / sd - 1) < 3 / np.sqrt(2 * draws) + 0.15
    assert info["khat"] < KHAT_NOTE
    assert vi_problems(info) == []
    assert info["elbo"].shape == (2000,) and np.all(np.isfinite(info["elbo"]))
    # late losses are lower than early ones: the optimiser got somewhere
    assert np.median(info["elbo"][-200:]) < np.median(info["elbo"][:50])
    assert info["guide"] == guide and info["steps"] == 2000 and info["seconds"] > 0
    lw = info["log_weights"]
    assert lw.shape == (draws,) and np.isclose(np.exp(lw).sum(), 1.0)


def test_same_seed_same_draws(data):
    a, _ = sample_vi(normal_model, (data,), draws=50, steps=100, seed=3)
    b, _ = sample_vi(normal_model, (data,), draws=50, steps=100, seed=3)
    np.testing.assert_array_equal(a["mu"], b["mu"])


@pytest.mark.parametrize("guide", ["lowrank", "meanfield"])
def test_a_gaussian_guide_on_a_funnel_is_flagged(guide):
    _, info = sample_vi(funnel, (), draws=1000, steps=2000, guide=guide)
    assert info["khat"] > KHAT_WARN, info["khat"]  # measured 1.3-2.9 over five seeds
    problems = vi_problems(info)
    assert len(problems) == 1 and "not reliable" in problems[0] and "NUTS" in problems[0]


def test_problems_in_words():
    assert vi_problems({"khat": 0.3}) == []
    (note,) = vi_problems({"khat": 0.6})
    assert "rough" in note and "intervals" in note
    assert "not reliable" in vi_problems({"khat": float("inf")})[0]
    assert "not checked" in vi_problems({"khat": float("nan")})[0]
    assert "not a number" in vi_problems({"khat": 0.1, "elbo": np.array([3.0, np.nan])})[0]


def test_log_ratios_equal_those_on_the_unconstrained_space():
    """log p(θ, y) − log q(θ) at constrained draws equals −U(z) − log q(z) at z = T⁻¹(θ)."""
    import jax
    from jax.flatten_util import ravel_pytree
    from numpyro.infer import SVI, Trace_ELBO
    from numpyro.infer.autoguide import AutoLowRankMultivariateNormal
    from numpyro.infer.util import potential_energy, unconstrain_fn
    from numpyro.optim import Adam

    from bayes_modirl.inference.vi import _draw

    y = np.random.default_rng(1).normal(0.3, 0.5, 20)
    guide = AutoLowRankMultivariateNormal(constrained_model)
    svi = SVI(constrained_model, guide, Adam(0.01), Trace_ELBO())
    params = svi.run(jax.random.key(0), 300, y, progress_bar=False).params
    log_q, log_p, sites = _draw(
        constrained_model, guide, params, (y,), {}, jax.random.split(jax.random.key(1), 8)
    )
    posterior = guide.get_posterior(params)
    for i in range(8):
        z = unconstrain_fn(constrained_model, (y,), {}, {k: sites[k][i] for k in "swz"})
        expected = -potential_energy(constrained_model, (y,), {}, z) - posterior.log_prob(
            ravel_pytree(z)[0]
        )
        assert np.isclose(log_p[i] - log_q[i], float(expected), rtol=1e-4, atol=1e-3)
    assert np.allclose(sites["w"].sum(-1), 1, atol=1e-5)
    assert np.allclose(sites["z"].sum(-1), 0, atol=1e-5)


def test_flow_guide_and_bad_arguments(data):
    samples, info = sample_vi(constrained_model, (data[:20],), draws=30, steps=50, guide="flow")
    assert samples["w"].shape == (1, 30, 3) and np.isfinite(info["khat"])
    _, few = sample_vi(normal_model, (data,), draws=10, steps=50)
    assert np.isnan(few["khat"]) and np.isclose(np.exp(few["log_weights"]).sum(), 1.0)
    with pytest.raises(ValueError, match="guide must be one of"):
        sample_vi(normal_model, (data,), guide="laplace")
    with pytest.raises(ValueError, match="rank applies"):
        sample_vi(normal_model, (data,), guide="meanfield", rank=2)


# in the slow tier; the same cohort model runs under sample_vi in the fast tier in
# tests/workflow/test_hierarchical.py::test_cli_hierarchical_vi
@pytest.mark.slow
def test_runs_on_the_hierarchical_model(qtables):
    """The cohort model exactly as ``run_hierarchical`` calls it (arguments taken from that
    call, so the test follows the model's signature as it changes)."""
    import bayes_modirl.inference.chains as chains
    from bayes_modirl.inference.hierarchical import CohortDesign, run_hierarchical
    from bayes_modirl.workflow.fit import subject_arrays
    from bayes_modirl.workflow.simulate import simulate_study

    w = np.array([[0.6, 0.2, 0.2], [0.6, 0.2, 0.2], [0.2, 0.2, 0.6], [0.2, 0.2, 0.6]])
    study = simulate_study(w, 30.0, n_subjects=4, n_trials=1, n_steps=100, seed=8, qtables=qtables)
    steps = study.steps.astype({"trial": str})
    subjects = list(dict.fromkeys(steps["subject"]))
    F, actions, mask = subject_arrays(steps, qtables, subjects)

    class Captured(Exception):
        pass

    call = {}

    def capture(model, model_args, model_kwargs, **_):
        call.update(model=model, args=model_args, kwargs=model_kwargs)
        raise Captured

    mp = pytest.MonkeyPatch()
    mp.setattr(chains, "sample_chains", capture)
    try:
        with pytest.raises(Captured):
            design = CohortDesign(group=np.array([0, 0, 1, 1]), groups=["A", "B"])
            run_hierarchical(F, actions, mask, design=design)
    finally:
        mp.undo()
    draws = 100
    samples, info = sample_vi(call["model"], call["args"], call["kwargs"], draws=draws, steps=300)
    assert samples["w"].shape == (1, draws, 4, 3)
    assert np.allclose(samples["w"].sum(-1), 1, atol=1e-4)
    assert samples["w_diff"].shape == (1, draws, 1, 3)
    assert np.isfinite(info["khat"])
    assert info["log_weights"].shape == (draws,)
