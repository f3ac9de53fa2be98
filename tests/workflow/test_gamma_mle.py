"""Maximum likelihood with free discount factors, against the truth and against NUTS."""

from __future__ import annotations

import numpy as np
import pytest

import bayes_modirl as bm
from bayes_modirl.inference import fit_arrays
from bayes_modirl.inference.gamma_splines import FreeGamma
from bayes_modirl.inference.mle import fit_mle
from bayes_modirl.workflow.fit import load_fit
from bayes_modirl.workflow.io import state_columns
from bayes_modirl.world.qgamma import gamma_qtables

TRUE_GAMMA = np.array([0.6, 0.95, 0.8])
TRUE_W = (0.5, 0.3, 0.2)
ETA = 30.0
WORLD = bm.WorldConfig().with_gamma(tuple(TRUE_GAMMA))
INFORMED = [0, 2]  # the target's and the walkway's γ; the obstacle's is weakly identified


def _steps(seed: int):
    return bm.simulate_study(TRUE_W, ETA, n_trials=4, n_steps=300, seed=seed, config=WORLD).steps


@pytest.fixture(scope="module")
def steps():
    return _steps(1)


@pytest.fixture(scope="module")
def mle(steps):
    return bm.fit(steps, method="mle", eta=ETA, gamma="free", world=WORLD)


@pytest.fixture(scope="module")
def nuts(steps):
    return bm.fit(steps, eta=ETA, gamma="free", world=WORLD, draws=500, warmup=400, seed=1)


def _moments(fit, name):
    summary = fit.fits[0].summary[name]
    return np.asarray(summary["mean"], float), np.asarray(summary["sd"], float)


def test_mle_gamma_of_target_and_walkway_within_three_sd_of_the_truth(mle):
    gamma, sd = _moments(mle, "gamma")
    assert mle.fits[0].datatree.attrs["converged"] == 1
    assert np.all(np.abs(gamma - TRUE_GAMMA)[INFORMED] < 3 * sd[INFORMED]), (gamma, sd)


def test_free_gamma_fits_have_their_heldout_quality(mle, nuts):
    """Both estimators of a free-γ fit are judged on held-out trials, each fold refitting
    the γs (the same folds: the held-out refits are maximum likelihood either way)."""
    held = [f.fits[0].summary["fit_quality"]["heldout"] for f in (mle, nuts)]
    assert held[0]["n_folds"] == 4 and "γ refitted" in held[0]["method"]
    assert held[0] == held[1]
    # the η = 30 walker: the modules beat its action frequencies (no warning)
    assert held[0]["difference"] > 2 * held[0]["difference_se"] > 0


def test_mle_agrees_with_the_nuts_posterior_mean_within_its_sd(mle, nuts):
    for name, idx in (("gamma", INFORMED), ("weights", [0, 1, 2])):
        estimate, _ = _moments(mle, name)
        mean, sd = _moments(nuts, name)
        assert np.all(np.abs(estimate - mean)[idx] < sd[idx]), (name, estimate, mean, sd)
    # where the posterior is close to normal (the walkway's γ, far from the range's ends),
    # the delta-method standard error matches the posterior sd
    _, se = _moments(mle, "gamma")
    _, sd = _moments(nuts, "gamma")
    assert se[2] == pytest.approx(sd[2], rel=0.2)


def test_summary_interval_is_clipped_and_the_obstacle_is_warned(mle):
    gamma = mle.fits[0].summary["gamma"]
    assert np.all(np.asarray(gamma["hdi_low"]) >= 0.5)
    assert np.all(np.asarray(gamma["hdi_high"]) <= 0.99)
    assert np.all(np.asarray(gamma["hdi_low"]) < gamma["mean"])
    warnings = " ".join(mle.fits[0].summary["diagnostics"]["warnings"])
    assert "'obstacle' is weakly identified" in warnings
    assert "'walkway' is weakly identified" not in warnings


def test_saved_fit_reloads_with_the_same_gamma_and_draws_the_horizons(mle, tmp_path):
    written = mle.save(tmp_path)
    assert tmp_path / "horizon.png" in written
    reloaded = load_fit(tmp_path)
    for key, values in mle.fits[0].summary["gamma"].items():
        assert reloaded.fits[0].summary["gamma"][key] == pytest.approx(values), key
    assert mle.summary()["gamma_mean"].notna().all()


def test_gamma_at_an_end_of_its_range_has_no_standard_error(capsys):
    """Seed 0: the target's likelihood rises up to γ = 0.5, so no Laplace interval."""
    fit = bm.fit(_steps(0), method="mle", eta=ETA, gamma="free", world=WORLD)
    gamma = fit.fits[0].summary["gamma"]
    assert gamma["mean"][0] == pytest.approx(0.5, abs=1e-3)
    assert gamma["sd"][0] is None and gamma["hdi_low"][0] is None
    assert gamma["sd"][2] is not None
    assert "discount factor of module 'target' lies at the end" in " ".join(
        fit.fits[0].summary["diagnostics"]["warnings"]
    )


@pytest.mark.parametrize("kwargs", [{"eta": None}, {"eta": ETA, "action_bias": True}])
def test_free_eta_and_action_bias_converge_to_the_same_optimum_from_every_start(steps, kwargs):
    states = steps[state_columns(WORLD.module_names)].to_numpy()
    actions = steps["action"].to_numpy()
    tables = gamma_qtables()
    fits = [
        fit_mle(None, actions, gamma=FreeGamma(tables, states), gamma_starts=[g], **kwargs)
        for g in (0.6, 0.9)
    ]
    for est in fits:
        assert est.converged, est.message
        assert est.gamma_sd is not None and est.w_sd is not None
    assert fits[0].log_likelihood == pytest.approx(fits[1].log_likelihood, abs=1e-6)
    np.testing.assert_allclose(fits[0].gamma[INFORMED], fits[1].gamma[INFORMED], atol=1e-4)
    if kwargs["eta"] is None:
        assert fits[0].eta_sd is not None
    else:
        assert fits[0].action_bias_sd is not None


def test_mle_refuses_features_with_free_gamma_and_states_without_tables():
    tables = gamma_qtables()
    states = np.zeros((5, 3), int)
    actions = np.zeros(5, int)
    with pytest.raises(bm.InputError, match="states"):
        fit_mle(np.zeros((5, 3, 5)), actions, gamma=FreeGamma(tables, states))
    with pytest.raises(bm.InputError, match="gamma=FreeGamma"):
        fit_arrays(np.zeros((5, 3, 5)), actions, method="mle", states=states)
    with pytest.raises(bm.InputError, match="gamma_starts"):
        fit_mle(None, actions, gamma=FreeGamma(tables, states), gamma_starts=[0.995])


def test_horizons_plot_draws_a_posterior_and_an_estimate_side_by_side(mle, nuts):
    fig = bm.plot_horizons({"nuts": nuts.fits[0].datatree, "mle": mle.fits[0].datatree})
    lines = [len(ax.lines) for ax in fig.axes]
    assert lines == [1, 1, 1]  # the estimate's line; the posterior is a histogram
    assert all(len(ax.patches) >= 1 for ax in fig.axes)
