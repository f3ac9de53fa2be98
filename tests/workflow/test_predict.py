"""Posterior prediction with the action bias: walks and action-frequency checks use it."""

import numpy as np
import pytest

import bayes_modirl as bm
from bayes_modirl.workflow.simulate import simulate_study


@pytest.fixture(scope="module")
def biased(qtables):
    bias = np.array([0.0, 0.0, 1.5, 0.0, 0.0])
    st = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=200, seed=6,
                        qtables=qtables, action_bias=bias)  # fmt: skip
    res = bm.fit(st.steps, qtables=qtables, method="nuts", seed=0, draws=150, warmup=150, chains=2)
    return st, res


def test_draws_of_the_bias_match_those_of_the_weights(biased, qtables):
    st, res = biased
    dt = res.fits[0].datatree
    w, _ = bm.posterior_draws(dt, n=30, seed=4)
    b = bm.posterior_action_bias(dt, n=30, seed=4)
    assert b.shape == (30, 5) and np.allclose(b.sum(axis=1), 0.0, atol=1e-4)
    post = dt["posterior"].dataset.stack(sample=("chain", "draw"))
    # the same draws: each row of b belongs to the row of w with the same index
    i = int(np.flatnonzero(np.all(np.isclose(post["w"].values.T, w[0]), axis=1))[0])
    assert np.allclose(post["action_bias"].values[:, i], b[0])
    fixed = bm.fit(st.steps, qtables=qtables, eta=30.0, draws=50, warmup=50, chains=1).fits[0]
    assert fixed.summary["action_bias"] is None  # off with a fixed eta
    assert bm.posterior_action_bias(fixed.datatree, n=5) is None


def test_checks_and_walks_use_the_bias(biased, qtables):
    st, res = biased
    dt = res.fits[0].datatree
    w, eta = bm.posterior_draws(dt, n=40, seed=1)
    b = bm.posterior_action_bias(dt, n=40, seed=1)
    steps = st.steps
    straight = qtables.config.turns_deg.index(0.0)
    share = np.mean(steps["action"] == straight)
    expected = {}
    for label, bias in (("with", b), ("without", None)):
        chk = bm.action_frequency_check(steps, w, eta, qtables, seed=0, action_bias=bias)
        rows = chk[(chk["module"] == "walkway") & (chk["action"] == straight)]
        expected[label] = float(np.average(rows["expected"], weights=rows["n"]))
    # the model with its bias predicts the observed share of straight steps; without, fewer
    assert abs(expected["with"] - share) < 0.03 < share - expected["without"]
    lay = bm.sample_layout(qtables.config, np.random.default_rng(0))
    walks = bm.predict_walks(w[:3], eta[:3], lay, qtables, n_steps=20, action_bias=b[:3])
    assert len(walks) == 3 * 21
    with pytest.raises(ValueError, match="action_bias must have shape"):
        bm.predict_walks(w[:3], eta[:3], lay, qtables, n_steps=5, action_bias=b[:2])
