"""Leave-one-trial-out LOO prefers the true module set."""

import numpy as np
import pytest

from bayes_modirl.workflow.compare import compare_module_sets
from bayes_modirl.workflow.simulate import simulate_study


@pytest.fixture(scope="module")
def table(qtables):
    # the obstacle module has zero weight: the true module set is {target, walkway}
    st = simulate_study(
        [0.5, 0.0, 0.5], 30.0, n_subjects=1, n_trials=6, n_steps=200, seed=12, qtables=qtables
    )
    sets = {
        "target+walkway": ["target", "walkway"],
        "all": ["target", "obstacle", "walkway"],
        "target+obstacle": ["target", "obstacle"],
    }
    cmp, fits = compare_module_sets(
        st.steps, qtables, sets, eta=30.0, draws=300, warmup=300, chains=2, seed=0
    )
    return cmp, fits


def test_loo_is_by_trial(table):
    _, fits = table
    for dt in fits.values():
        assert dt["log_likelihood"].dataset["action"].sizes["trial"] == 6


def test_loo_prefers_the_true_module_set(table):
    cmp, _ = table
    elpd = cmp["elpd"]
    # dropping a used module is clearly worse ...
    wrong = cmp.loc["target+obstacle"]
    assert elpd["target+walkway"] - elpd["target+obstacle"] > 2 * wrong["dse"]
    # ... while adding the unused one does not help
    assert elpd["all"] <= elpd["target+walkway"] + 2 * max(cmp.loc["all"]["dse"], 1e-9)
    assert cmp.index[-1] == "target+obstacle"
    assert np.isfinite(elpd).all()
