"""benchmarks/previous_action.py: the held-out gain from the previous action finds a real
dependence and none where the walker has none."""

import numpy as np
import pytest
from scipy.special import log_softmax

from benchmarks.previous_action import MODELS, design, encoded, fit, held_out, logits


@pytest.fixture(scope="module")
def scores(qtables):
    out = {}
    for rate in ("exact", "sticky"):
        F, a, prev, trial = design(encoded(rate, 0, qtables), qtables)
        out[rate] = [held_out(F, a, prev, trial, m) for m in MODELS]
    return out


def test_previous_action_gain_only_where_there_is_one(scores):
    exact, sticky = scores["exact"], scores["sticky"]
    assert exact[1] > exact[0] + 0.2  # the module values explain the walker
    assert exact[2] - exact[1] < 0.005  # a Markov walker: the extra logits only cost
    assert sticky[2] - sticky[1] > 0.08  # 30 % repeated actions: found


def test_conditional_logit_gradient_and_frequencies(qtables):
    """The fit of the frequency model is the log of the observed action shares."""
    F, a, prev, _ = design(encoded("exact", 1, qtables), qtables)
    theta = fit(F, a, prev, "frequency")
    lp = log_softmax(logits(theta, F[:1], prev[:1], "frequency"), axis=1)[0]
    share = np.bincount(a, minlength=F.shape[2]) / len(a)
    assert np.allclose(np.exp(lp), share, atol=2e-3)
