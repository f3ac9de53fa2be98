"""`fit` and `bayes-modirl fit`: schema, per-subject fits, saved results, bad files."""

import json

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit
from bayes_modirl.workflow.simulate import simulate_study, write_study

SCHEMA_FIT_KEYS = {
    "subject",
    "n_steps",
    "weights",
    "eta",
    "beta",
    "action_bias",
    "gamma",
    "fit_quality",
    "diagnostics",
    "seconds",
}


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory, qtables):
    folder = tmp_path_factory.mktemp("study")
    st = simulate_study(
        [[0.5, 0.3, 0.2], [0.2, 0.2, 0.6]],
        30.0,
        n_subjects=2,
        n_trials=2,
        n_steps=300,
        seed=21,
        qtables=qtables,
    )
    write_study(st, folder)
    return folder


def _json(capsys, argv):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # exactly one JSON object
    return json.loads(out)


def test_json_schema_pooled_mle(study_dir, capsys):
    res = _json(
        capsys, ["fit", str(study_dir / "steps.csv"), "--method", "mle", "--eta", "30", "--json"]
    )
    assert res["method"] == "mle" and res["modules"] == ["target", "obstacle", "walkway"]
    (f,) = res["fits"]
    assert set(f) == SCHEMA_FIT_KEYS
    assert f["subject"] is None and f["n_steps"] == 1200 and f["eta"] is None
    assert f["action_bias"] is None  # off by default with a fixed eta
    assert set(f["weights"]) == {"mean", "sd", "hdi_low", "hdi_high"}
    assert all(len(v) == 3 for v in f["weights"].values())
    assert set(f["fit_quality"]) == {
        "log_score_per_step",
        "uniform_log_score",
        "marginal_log_score",
        "pseudo_r2",
        "accuracy",
        "baseline_accuracy",
        "heldout",
    }
    assert f["fit_quality"]["pseudo_r2"] > 0.1  # the simulated walker is well explained
    held = f["fit_quality"]["heldout"]  # 2 subjects x 2 trials: each by the other three
    assert held["n_folds"] == 4 and "fixed at 30" in held["method"]
    assert held["difference"] > 4 * held["difference_se"]
    assert set(f["diagnostics"]) == {
        "r_hat_max",
        "ess_bulk_min",
        "ess_tail_min",
        "divergences",
        "warnings",
    }
    assert np.isclose(sum(f["weights"]["mean"]), 1.0)


def test_by_subject_recovers_each_subject(study_dir, capsys):
    res = _json(
        capsys,
        [
            "fit",
            str(study_dir / "steps.csv"),
            "--method",
            "mle",
            "--eta",
            "30",
            "--by-subject",
            "--json",
        ],
    )
    truth = json.loads((study_dir / "truth.json").read_text())["weights"]
    assert [f["subject"] for f in res["fits"]] == ["S01", "S02"]
    for f in res["fits"]:
        w = np.array(f["weights"]["mean"])
        sd = np.array(f["weights"]["sd"])
        true = np.array(list(truth[f["subject"]].values()))
        assert np.all(np.abs(w - true) < 4 * sd + 1e-3), (f["subject"], w, true, sd)


# in the slow tier; covered in the fast tier by a NUTS --by-subject --out fit with free eta,
# reloaded: the saved fixture of tests/workflow/test_explain.py
@pytest.mark.slow
def test_nuts_by_subject_eta_free_and_saved_fit(study_dir, tmp_path, capsys):
    out = tmp_path / "fit"
    res = _json(
        capsys,
        [
            "fit",
            str(study_dir / "steps.csv"),
            "--by-subject",
            "--draws",
            "300",
            "--warmup",
            "300",
            "--chains",
            "2",
            "--json",
            "--out",
            str(out),
        ],
    )
    for f in res["fits"]:
        assert f["eta"] is not None and f["eta"]["mean"] > 0
        assert f["diagnostics"]["r_hat_max"] < 1.05
    assert sorted(p.name for p in out.iterdir()) == [
        "fit.json",
        "fit_S01.nc",
        "fit_S02.nc",
        "summary.csv",
    ]
    dt = xr.open_datatree(out / "fit_S01.nc", engine="h5netcdf")
    assert dt["posterior"]["w"].dims == ("chain", "draw", "module")
    assert list(dt["posterior"]["module"].values) == ["target", "obstacle", "walkway"]
    summary = pd.read_csv(out / "summary.csv")
    assert np.isclose(
        summary.loc[summary.subject == "S01", "mean"].to_numpy(), res["fits"][0]["weights"]["mean"]
    ).all()


def test_python_fit_equals_cli(study_dir, capsys):
    res = fit(study_dir / "steps.csv", method="mle", eta=30.0)
    cli = _json(
        capsys, ["fit", str(study_dir / "steps.csv"), "--method", "mle", "--eta", "30", "--json"]
    )
    assert np.allclose(
        res.to_json()["fits"][0]["weights"]["mean"], cli["fits"][0]["weights"]["mean"]
    )


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda d: d.assign(action=d["action"].where(d.index != 3, 9)),
            "line 5, column 'action': 9 is out of range 0..4",
        ),
        (
            lambda d: d.assign(s_walkway=d["s_walkway"].where(d.index != 0, 500)),
            "line 2, column 's_walkway': 500 is out of range 0..120",
        ),
        (lambda d: d.drop(columns=["s_obstacle"]), "missing column 's_obstacle'"),
        (
            lambda d: d.astype({"s_target": object}).assign(
                s_target=lambda x: x["s_target"].where(x.index != 7, "far")
            ),
            "line 9, column 's_target': expected an integer, got 'far'",
        ),
    ],
)
def test_bad_steps_file_one_line(study_dir, tmp_path, capsys, edit, message):
    steps = pd.read_csv(study_dir / "steps.csv")
    bad = tmp_path / "bad.csv"
    edit(steps).to_csv(bad, index=False)
    code = main(["fit", str(bad), "--method", "mle", "--eta", "30"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(bad) in err and message in err


def test_bad_fit_arguments(study_dir, capsys):
    assert main(["fit", str(study_dir / "steps.csv"), "--eta", "hot"]) == 2
    assert "eta must be a positive number or 'free'" in capsys.readouterr().err
    assert main(["fit", str(study_dir / "steps.csv"), "--method", "gridwalk"]) == 2
    assert "needs a fixed --eta" in capsys.readouterr().err


def test_mode_options_refused_outside_their_mode(study_dir):
    """Options of one kind of fit (a Dask client, groups) are an error in another."""
    with pytest.raises(InputError, match="by_subject"):
        fit(study_dir / "steps.csv", method="mle", client=object())
    with pytest.raises(InputError, match="groups apply to hierarchical"):
        fit(study_dir / "steps.csv", method="mle", groups={"S1": "a"})
