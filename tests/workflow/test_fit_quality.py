"""Fit quality reaches the user of `fit`: the JSON, ``summary.csv``, per subject of a
hierarchical fit (on that subject's steps), and a reloaded fit."""

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.inference import fit_quality
from bayes_modirl.inference.fit_quality import QUALITY_KEYS
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit, load_fit
from bayes_modirl.workflow.simulate import simulate_study, write_study


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study(
        [[0.5, 0.3, 0.2], [0.2, 0.2, 0.6]],
        30.0,
        n_subjects=2,
        n_trials=2,
        n_steps=150,
        seed=61,
        qtables=qtables,
    )


def test_by_subject_json_and_summary_csv(study, tmp_path, capsys):
    write_study(study, tmp_path)
    argv = ["fit", str(tmp_path / "steps.csv"), "--method", "mle", "--by-subject", "--json"]
    assert main([*argv, "--out", str(tmp_path / "fit")]) == 0
    fits = json.loads(capsys.readouterr().out)["fits"]
    summary = pd.read_csv(tmp_path / "fit" / "summary.csv")
    assert set(QUALITY_KEYS) <= set(summary.columns)
    for entry in fits:
        quality = entry["fit_quality"]
        assert quality["pseudo_r2"] > 0.1
        actions = study.steps.loc[study.steps["subject"] == entry["subject"], "action"]
        freq = np.bincount(actions, minlength=5) / len(actions)
        seen = freq > 0
        assert quality["marginal_log_score"] == pytest.approx(
            np.sum(freq[seen] * np.log(freq[seen]))
        )
        assert quality["baseline_accuracy"] == pytest.approx(freq.max())
        rows = summary[summary["subject"] == entry["subject"]]
        assert np.allclose(rows["pseudo_r2"], quality["pseudo_r2"])
    reloaded = load_fit(tmp_path / "fit", ci_prob=0.94).to_json()["fits"]
    assert [f["fit_quality"] for f in reloaded] == [f["fit_quality"] for f in fits]


@pytest.mark.filterwarnings("ignore::bayes_modirl.inference.SamplerWarning")
def test_hierarchical_fit_quality_per_subject(study, qtables, tmp_path):
    # the subjects have different lengths, so padding is in play
    steps = study.steps[~((study.steps["subject"] == "S02") & (study.steps["step"] >= 100))]
    res = fit(
        steps,
        hierarchical=True,
        eta=30.0,
        draws=100,
        warmup=100,
        chains=1,
        seed=0,
        qtables=qtables,
    )
    out = res.to_json()["fits"]
    assert [f["subject"] for f in out] == ["S01", "S02", "population"]
    assert out[-1]["fit_quality"] is None
    prob = res.datatree["predictive_mean"].dataset["action_prob"]
    for entry in out[:2]:
        mine = steps[steps["subject"] == entry["subject"]]
        p = prob.sel(subject=entry["subject"]).values[: len(mine)]
        quality = {k: v for k, v in entry["fit_quality"].items() if k != "heldout"}
        assert quality == pytest.approx(fit_quality(p, mine["action"].to_numpy()))
        assert entry["fit_quality"]["pseudo_r2"] > 0.05
        # held out: each subject's own trials, as a fit of that subject alone scores them
        # (by maximum likelihood on its other trials, η fixed, with the action bias)
        held = entry["fit_quality"]["heldout"]
        alone = fit(mine, method="mle", eta=30.0, qtables=qtables).fits[0].summary
        expected = alone["fit_quality"]["heldout"]
        assert held["n_folds"] == 2 and "not the population model" in held["method"]
        for key in ("log_score_per_step", "bias_only_log_score_per_step", "difference"):
            assert held[key] == pytest.approx(expected[key], rel=1e-4), key
        assert held["difference"] > 2 * held["difference_se"]  # η = 30: the modules matter
    assert "heldout" not in (out[-1]["fit_quality"] or {})
    res.save(tmp_path / "fit")
    reloaded = load_fit(tmp_path / "fit").to_json()["fits"]
    assert [f["fit_quality"] for f in reloaded] == [f["fit_quality"] for f in out]


@pytest.mark.parametrize("by_subject", [False, True])
def test_every_fit_reports_its_heldout_quality(qtables, by_subject, tmp_path):
    """``fit`` (pooled and by subject) carries ``fit_quality.heldout``, its summary table
    the ``heldout_*`` columns, and a saved fit gives them back; the walker who keeps to its
    preferences gets the warning."""
    own = simulate_study(
        [0.5, 0.3, 0.2], 0.3, n_trials=3, n_steps=200, seed=1, qtables=qtables,
        action_bias=[1.0, 0.0, 1.5, 0.0, -2.5],
    )  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit(own.steps, method="mle", qtables=qtables, by_subject=by_subject)
    held = result.fits[0].summary["fit_quality"]["heldout"]
    assert held["n_folds"] == 3
    assert any("held-out trials" in str(w.message) for w in caught)
    assert any("held-out" in w for w in result.fits[0].summary["diagnostics"]["warnings"])
    table = result.summary()
    assert table["heldout_difference"].iloc[0] == pytest.approx(held["difference"])
    result.save(tmp_path)
    assert load_fit(tmp_path).fits[0].summary["fit_quality"]["heldout"] == held
