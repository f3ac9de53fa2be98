"""Safe outputs: an interrupted fit, simulation or sweep leaves no partial file, and saved fits
reload and reproduce their summaries."""

import json

import pandas as pd
import pytest
import xarray as xr

from bayes_modirl.workflow import experiments
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit, load_fit
from bayes_modirl.workflow.simulate import simulate_study, write_study


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study(
        [[0.5, 0.3, 0.2], [0.2, 0.3, 0.5]],
        20.0,
        n_subjects=2,
        n_trials=2,
        n_steps=30,
        seed=41,
        qtables=qtables,
    )


def _files(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


def _half_then_fail(self, path, *args, **kwargs):
    """A writer that writes part of its output, then fails (a full disk, a killed process)."""
    with open(path, "w") as f:
        f.write("partial")
    raise OSError("disk full")


def test_an_interrupted_save_leaves_no_partial_file(study, qtables, tmp_path, monkeypatch):
    result = fit(study.steps, method="mle", eta=20.0, by_subject=True, qtables=qtables)
    out = tmp_path / "fit"
    result.save(out)
    before = {name: (out / name).read_bytes() for name in _files(out)}
    # the second subject's NetCDF fails half-way: nothing of the new save appears
    real = xr.DataTree.to_netcdf
    calls = {"n": 0}

    def second_fails(self, path, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            return _half_then_fail(self, path)
        return real(self, path, *args, **kwargs)

    monkeypatch.setattr(xr.DataTree, "to_netcdf", second_fails)
    other = fit(study.steps, method="mle", eta=25.0, by_subject=True, qtables=qtables)
    with pytest.raises(OSError, match="disk full"):
        other.save(out)
    assert {name: (out / name).read_bytes() for name in _files(out)} == before
    fresh = tmp_path / "fresh"
    calls["n"] = 0
    with pytest.raises(OSError, match="disk full"):
        other.save(fresh)
    assert _files(fresh) == []


def test_an_interrupted_cli_fit_writes_nothing(study, tmp_path, monkeypatch, capsys):
    write_study(study, tmp_path)
    monkeypatch.setattr(pd.DataFrame, "to_csv", _half_then_fail)
    out = tmp_path / "fit"
    code = main(
        ["fit", str(tmp_path / "steps.csv"), "--method", "mle", "--eta", "20", "--out", str(out)]
    )
    assert code == 2 and "disk full" in capsys.readouterr().err
    assert _files(out) == []


def test_an_interrupted_simulation_writes_nothing(study, tmp_path, monkeypatch):
    real = pd.DataFrame.to_csv
    calls = {"n": 0}

    def third_fails(self, path, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:  # trajectories and layout are written, steps fails
            raise KeyboardInterrupt
        return real(self, path, *args, **kwargs)

    monkeypatch.setattr(pd.DataFrame, "to_csv", third_fails)
    with pytest.raises(KeyboardInterrupt):
        write_study(study, tmp_path / "sim")
    assert _files(tmp_path / "sim") == []


def test_an_interrupted_sweep_writes_nothing(qtables, tmp_path, monkeypatch):
    """A figure of ``reproduce`` fails while writing its PNGs: none of its files appear."""
    real = experiments.save
    calls = {"n": 0}

    def second_png_fails(fig, path, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            with open(path, "w") as f:
                f.write("partial")
            raise OSError("disk full")
        return real(fig, path, *args, **kwargs)

    monkeypatch.setattr(experiments, "save", second_png_fails)
    with pytest.raises(OSError, match="disk full"):
        experiments.reproduce("fig3", tmp_path, quick=True, qtables=qtables, progress=False)
    assert _files(tmp_path) == []


# gridwalk, mle, pooled nuts and hierarchical fits are reloaded in test_reproducibility
RELOAD_CASES = {
    "nuts-by-subject": {
        "method": "nuts",
        "by_subject": True,
        "draws": 100,
        "warmup": 100,
        "chains": 2,
    },
    "paper-ml": {"method": "paper-ml", "eta": 20.0},
}


@pytest.mark.parametrize(
    "case",
    [  # nuts-by-subject reloads in the saved fixture of test_explain.py
        pytest.param(c, marks=pytest.mark.slow) if c == "nuts-by-subject" else c
        for c in RELOAD_CASES
    ],
)
def test_saved_fits_reload_and_reproduce_their_summaries(study, qtables, tmp_path, case):
    result = fit(study.steps, qtables=qtables, seed=2, **RELOAD_CASES[case])
    result.save(tmp_path)
    back = load_fit(tmp_path)
    saved = json.loads((tmp_path / "fit.json").read_text())
    assert back.to_json() == saved == json.loads(json.dumps(result.to_json()))
    pd.testing.assert_frame_equal(back.summary(), result.summary())
