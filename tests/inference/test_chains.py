"""NUTS chains in worker processes: same draws as in-process, correct posterior, errors."""

import sys

import numpy as np
import numpyro
import numpyro.distributions as dist
import pytest

from bayes_modirl.inference.chains import sample_chains
from bayes_modirl.inference.nuts_core import NutsSettings


def normal_model(y, scale=None, *, n=2):
    """x ~ N(0, 1)^n, y ~ N(x, 1): the posterior of x is N(y / 2, 1 / 2)."""
    x = numpyro.sample("x", dist.Normal(0.0, 1.0).expand([n]).to_event(1))
    numpyro.deterministic("x2", 2 * x)
    numpyro.sample("y", dist.Normal(x, 1.0).to_event(1), obs=y)


def failing_model(y, scale=None, *, n=2):
    raise ValueError("model failed on purpose")


Y = np.array([1.0, -2.0])


@pytest.fixture(scope="module")
def both():
    opts = dict(settings=NutsSettings(warmup=200, draws=300, chains=2), seed=5)
    seq = sample_chains(normal_model, (Y, None), {"n": 2}, workers=0, **opts)
    par = sample_chains(normal_model, (Y, None), {"n": 2}, workers=2, **opts)
    return seq, par


def test_workers_give_the_same_draws_as_in_process(both):
    (s0, e0, w0), (s1, e1, w1) = both
    assert (w0, w1) == (0, 2)
    assert s0["x"].shape == (2, 300, 2) and e0["diverging"].shape == (2, 300)
    for k in s0:
        np.testing.assert_array_equal(s0[k], s1[k])
    for k in e0:
        np.testing.assert_array_equal(e0[k], e1[k])
    np.testing.assert_allclose(s0["x2"], 2 * s0["x"], rtol=1e-6)
    # the two chains are different chains
    assert not np.array_equal(s0["x"][0], s0["x"][1])


def test_draws_follow_the_posterior(both):
    import arviz as az

    (s, _, _), _ = both
    x = s["x"]
    for j in range(2):
        mcse = float(az.mcse(x[..., j]))
        assert abs(x[..., j].mean() - Y[j] / 2) < 4 * mcse, (j, x[..., j].mean(), mcse)
        assert abs(x[..., j].std() - np.sqrt(0.5)) < 0.1


def test_worker_failure_is_raised_and_main_module_restored():
    main = sys.modules["__main__"]
    before = (main.__dict__.get("__file__"), main.__dict__.get("__spec__"))
    with pytest.raises(RuntimeError, match="model failed on purpose"):
        settings = NutsSettings(warmup=5, draws=5, chains=2)
        sample_chains(failing_model, (Y, None), {"n": 2}, settings=settings, workers=2)
    assert (main.__dict__.get("__file__"), main.__dict__.get("__spec__")) == before
