"""The paper's figures reproduce at quick size: files, numbers that mean something, resuming."""

import json

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.experiments import (
    CURVE_ESTIMATORS,
    FIGURES,
    SWEEP,
    perturb_states,
    reproduce,
    sweep_summary,
)


@pytest.fixture(scope="module")
def made(tmp_path_factory, qtables):
    folder = tmp_path_factory.mktemp("repro")
    runs = reproduce("all", folder, quick=True, qtables=qtables, progress=False)
    return folder, runs


@pytest.fixture(scope="module")
def out(made):
    return made[0]


def test_every_figure_writes_png_csv_and_a_manifest(made):
    out, runs = made
    assert [r.name for r in runs] == list(FIGURES)
    assert all(r.made and r.seconds > 0 for r in runs)
    for r in runs:
        manifest = json.loads((out / f"{r.name}.json").read_text())
        assert manifest["files"] == list(r.files)
        assert manifest["settings"] == {"quick": True, "seed": 0}
        assert any(f.endswith(".png") for f in r.files) and any(f.endswith(".csv") for f in r.files)
        for f in r.files:
            data = (out / f).read_bytes()
            assert data[:4] == b"\x89PNG" if f.endswith(".png") else len(data) > 0
    assert not list(out.glob(".staging-*")) and not list(out.glob("*.tmp"))


def test_complete_figures_are_skipped_and_incomplete_ones_remade(made, qtables):
    out, _ = made
    stamp = {f: f.stat().st_mtime_ns for f in out.iterdir()}
    again = reproduce("all", out, quick=True, qtables=qtables, progress=False)
    assert not any(r.made for r in again)
    assert {f: f.stat().st_mtime_ns for f in out.iterdir()} == stamp  # nothing rewritten
    (out / "fig2.csv").unlink()  # an interrupted or damaged figure is made again
    runs = reproduce(["fig2", "fig3"], out, quick=True, qtables=qtables, progress=False)
    assert [r.made for r in runs] == [True, False]
    assert (out / "fig2.csv").is_file()
    forced = reproduce("fig3", out, quick=True, qtables=qtables, progress=False, force=True)
    assert forced[0].made
    other_seed = reproduce("fig6", out, quick=True, seed=1, qtables=qtables, progress=False)
    assert other_seed[0].made  # other settings: the outputs are not the ones asked for


def test_cli_reports_skipped_figures(out, capsys):
    assert main(["reproduce", "fig5", "--quick", "--out", str(out)]) == 0
    line = capsys.readouterr().out
    assert line.startswith("fig5: complete, skipped") and "fig5.png" in line


def test_fig2_statistics_order(out):
    df = pd.read_csv(out / "fig2.csv").set_index("weights")
    assert df.loc["mixed (0.5, 0.3, 0.2)", "on_walkway"] > df.loc["target only", "on_walkway"]
    assert df.loc["target only", "targets_touched"] > df.loc["obstacle only", "targets_touched"]


def test_fig3_likelihood_peaks_near_the_truth(out):
    df = pd.read_csv(out / "fig3.csv")
    best = df.loc[df["log_likelihood"].idxmax(), ["target", "obstacle", "walkway"]].to_numpy()
    assert np.sqrt(np.mean((best - [0.5, 0.3, 0.2]) ** 2)) < 0.15


def test_fig4_sweeps_every_estimator_over_the_grid(out):
    df = pd.read_csv(out / "fig4.csv")
    assert list(dict.fromkeys(df["estimator"])) == list(SWEEP)
    assert (df["rms"] >= 0).all()
    assert df.groupby("estimator").size().nunique() == 1  # every estimator saw every data set
    truth = df[["w_target", "w_obstacle", "w_walkway"]].to_numpy()
    est = df[["est_target", "est_obstacle", "est_walkway"]].to_numpy()
    np.testing.assert_allclose(df["rms"], np.sqrt(np.mean((est - truth) ** 2, axis=1)))
    assert df.groupby("estimator")["rms"].mean().loc[["mle", "nuts", "gridwalk"]].max() < 0.2
    summary = pd.read_csv(out / "fig4_summary.csv").set_index("estimator")
    assert list(summary.index) == list(SWEEP)
    timings = pd.read_csv(out / "fig4_timings.csv").set_index("stage")
    assert {"simulate", "simulate + mle", *SWEEP} <= set(timings.index)
    assert timings.loc["simulate + mle", "seconds"] == pytest.approx(
        timings.loc["simulate", "seconds"] + timings.loc["mle", "seconds"]
    )


def test_sweep_summary_counts_shares_and_two_task_points():
    per_grid = pd.DataFrame(
        {
            "estimator": ["a"] * 4,
            "w_target": [0.0, 0.5, 0.5, 1.0],
            "w_obstacle": [0.5, 0.0, 0.25, 0.0],
            "w_walkway": [0.5, 0.5, 0.25, 0.0],
            "rms": [0.05, 0.2, 0.4, 0.12],
        }
    )
    row = sweep_summary(per_grid).iloc[0]
    assert row["share_le_0.1"] == 0.25 and row["share_le_0.15"] == 0.5
    assert row["max_rms"] == 0.4 and row["max_rms_two_tasks"] == 0.2


def test_fig7_curves_have_both_estimators(out):
    for name in ("fig7a", "fig7b", "fig7c", "fig7d"):
        df = pd.read_csv(out / f"{name}.csv")
        assert set(df["estimator"]) == set(CURVE_ESTIMATORS)
        assert df.groupby(["value", "estimator"]).size().nunique() == 1
        assert df["converged"].all()
    a = pd.read_csv(out / "fig7a.csv")
    mean = a.groupby("value")["rms"].mean()
    assert mean.loc[300] < mean.loc[50]  # more data, smaller error


def test_perturbation_probability_follows_bin_area(qtables):
    cfg = qtables.config
    rng = np.random.default_rng(0)
    near = np.full((4000, 3), 1 * 11 + 5)  # smallest non-contact bins of every module
    far = np.full((4000, 3), 10 * 11 + 0)  # the largest bins
    changed_near = (perturb_states(near, 1.0, cfg, rng) != near).mean()
    changed_far = (perturb_states(far, 1.0, cfg, rng) != far).mean()
    assert changed_near < 0.1 < 0.5 < changed_far
    assert (perturb_states(far, 0.0, cfg, rng) == far).all()


def test_unknown_figure():
    with pytest.raises(InputError, match="unknown figure"):
        reproduce(["fig9"], "unused", quick=True)


@pytest.mark.slow
def test_gridwalk_vs_nuts_quick(tmp_path, qtables):
    (run,) = reproduce("gridwalk-vs-nuts", tmp_path, quick=True, qtables=qtables, progress=False)
    assert run.made
    df = pd.read_csv(tmp_path / "gridwalk-vs-nuts.csv")
    assert set(df["n_modules"]) == {3, 5} and set(df["sampler"]) == {"gridwalk", "nuts"}
    assert (tmp_path / "gridwalk-vs-nuts.png").read_bytes()[:4] == b"\x89PNG"
