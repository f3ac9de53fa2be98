"""Recovery in the simulated world, end to end: simulate -> (encode) -> fit.

Tolerances are posterior standard deviations (plus Monte Carlo error), with fixed seeds.
"""

import arviz_stats
import numpy as np
import pytest

from bayes_modirl.workflow.encode import encode_files
from bayes_modirl.workflow.fit import fit
from bayes_modirl.workflow.simulate import simulate_study, write_study

OPTS = {"draws": 500, "warmup": 400, "chains": 2}


def _z(dt, var, truth):
    draws = dt["posterior"][var]
    mean = draws.mean(("chain", "draw")).values
    sd = draws.std(("chain", "draw")).values
    mcse = arviz_stats.mcse(dt, var_names=[var])[var].values
    return np.abs(mean - np.asarray(truth)) / np.sqrt(sd**2 + mcse**2)


@pytest.mark.parametrize("w_true", [(0.5, 0.3, 0.2), (0.6, 0.0, 0.4)])
def test_nuts_eta_known_recovers_world_weights(qtables, w_true):
    """Four chains: with a weight at the simplex's boundary, R-hat of two chains of 500
    draws scatters about 1.01 from seed to seed (1.003-1.013 over seeds 0-2), of four
    chains below it (1.004-1.009)."""
    st = simulate_study(w_true, 30.0, n_trials=2, n_steps=300, seed=31, qtables=qtables)
    res = fit(st.steps, eta=30.0, qtables=qtables, seed=0, **{**OPTS, "chains": 4})
    dt = res.fits[0].datatree
    assert np.all(_z(dt, "w", w_true) < 3), _z(dt, "w", w_true)
    assert res.fits[0].summary["diagnostics"]["r_hat_max"] < 1.01


# in the slow tier; covered in the fast tier by CSV -> encode -> NUTS with free eta:
# tests/workflow/test_own_world.py::test_four_module_world_recovers_its_weights
@pytest.mark.slow
def test_end_to_end_raw_csvs_eta_free(qtables, tmp_path):
    """Raw trajectory files -> encode -> NUTS with η free recovers the simulator's w and η."""
    w_true, eta_true = (0.5, 0.3, 0.2), 30.0
    st = simulate_study(w_true, eta_true, n_trials=4, n_steps=300, seed=32, qtables=qtables)
    write_study(st, tmp_path)
    steps, _ = encode_files(tmp_path / "trajectories.csv", tmp_path / "layout.csv")
    res = fit(steps, qtables=qtables, seed=1, **OPTS)
    dt = res.fits[0].datatree
    assert np.all(_z(dt, "w", w_true) < 3), _z(dt, "w", w_true)
    assert _z(dt, "eta", eta_true) < 3
    # the interval is informative, not just wide
    assert max(res.fits[0].summary["weights"]["sd"]) < 0.12
