"""Hierarchical fits with free discount factors: subject γ around a population γ."""

from __future__ import annotations

import numpy as np
import pytest

import bayes_modirl as bm
from bayes_modirl.workflow.fit import load_fit

TRUE_GAMMA = np.array([0.6, 0.95, 0.8])
WORLD = bm.WorldConfig().with_gamma(tuple(TRUE_GAMMA))
INFORMED = [0, 2]  # the target's and the walkway's γ; the obstacle's is weakly identified


@pytest.fixture(scope="module")
def fit():
    study = bm.simulate_study(
        (0.5, 0.3, 0.2), 30.0, n_subjects=3, n_trials=2, n_steps=200, seed=2, config=WORLD
    )
    return bm.fit(
        study.steps,
        hierarchical=True,
        eta=30.0,
        gamma="free",
        world=WORLD,
        draws=300,
        warmup=300,
        chains=2,
        seed=0,
    )


def test_population_gamma_of_target_and_walkway_within_three_sd_of_the_truth(fit):
    population = fit.fits[-1]
    assert population.subject == "population"
    mean = np.asarray(population.summary["gamma"]["mean"])
    sd = np.asarray(population.summary["gamma"]["sd"])
    assert np.all(np.abs(mean - TRUE_GAMMA)[INFORMED] < 3 * sd[INFORMED]), (mean, sd)
    assert "'obstacle' is weakly identified" in " ".join(
        population.summary["diagnostics"]["warnings"]
    )


def test_subject_gammas_are_in_the_tree_and_the_summaries(fit, tmp_path):
    post = fit.datatree["posterior"].dataset
    assert post["gamma"].dims == ("chain", "draw", "subject", "module")
    assert post["pop_gamma"].dims == ("chain", "draw", "group", "module")
    assert fit.datatree.attrs["gamma"] == "free"
    g = post["gamma"].values
    assert np.all((g > 0.5) & (g < 0.99))
    # every subject's view has its own γ; a reloaded fit gives the same summaries
    table = fit.summary()
    assert table["gamma_mean"].notna().all()
    fit.save(tmp_path)
    reloaded = load_fit(tmp_path)
    for a, b in zip(fit.fits, reloaded.fits, strict=True):
        assert b.summary["gamma"]["mean"] == pytest.approx(a.summary["gamma"]["mean"])
    # each subject's held-out quality: its own trials, the γs refitted in each fold
    for f in fit.fits[:-1]:
        held = f.summary["fit_quality"]["heldout"]
        assert held["n_folds"] == 2 and "γ refitted" in held["method"]
        assert held["difference"] == pytest.approx(
            held["log_score_per_step"] - held["bias_only_log_score_per_step"]
        )
    subjects = table[table["subject"] != "population"]
    assert subjects["heldout_difference"].notna().all()
