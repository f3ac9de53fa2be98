"""`bayes-modirl calibrate`: outputs, resuming after an interruption, refusing mixed settings,
the CLI; in the slow tier, uniform ranks for every sampler at the quick size and a
miscalibrated sampler that is caught."""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow import calibrate as cal
from bayes_modirl.workflow.cli import main

# a few seconds: Gridwalk on a small problem (its draws cost microseconds)
TINY = dataclasses.replace(
    cal.QUICK,
    simulations=8,
    hierarchical_simulations=2,
    n_kept=9,
    bins=5,
    n_steps=20,
    n_subjects=2,
    subject_steps=10,
    gridwalk_warmup=50,
    gridwalk_max_thin=20,
)


def _run(out, qtables, **kw):
    return cal.calibrate(
        out,
        settings=kw.pop("settings", TINY),
        samplers=kw.pop("samplers", ["gridwalk"]),
        qtables=qtables,
        progress=False,
        **kw,
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory, qtables):
    out = tmp_path_factory.mktemp("calibration")
    return out, _run(out, qtables)


def _ranks(out):
    return cal.read_ranks(out, "gridwalk").drop(columns="seconds")


def test_outputs(reference):
    out, report = reference
    assert sorted(p.name for p in out.iterdir()) == [
        "calibration.json",
        "gridwalk.png",
        "gridwalk_ranks.csv",
        "settings.json",
    ]
    table = pd.read_csv(out / "gridwalk_ranks.csv")
    assert list(table["simulation"]) == list(range(8))
    params = ["w_target", "w_obstacle", "w_walkway"]
    for p in params:
        assert table[f"rank_{p}"].between(0, TINY.n_kept).all()
    np.testing.assert_allclose(table[[f"truth_{p}" for p in params]].sum(axis=1), 1.0)
    res = report["samplers"]["gridwalk"]
    assert set(res["parameters"]) == set(params)
    assert all(set(t) == {"chi_square", "ks", "ecdf"} for t in res["parameters"].values())
    p_values = [v for t in res["parameters"].values() for v in t.values()]
    assert res["adjusted_p"] == pytest.approx(min(1.0, len(p_values) * min(p_values)))
    assert res["n_simulations"] == 8 and res["uniform"] == (res["adjusted_p"] >= 0.01)
    saved = json.loads((out / "calibration.json").read_text())
    assert saved["seed"] == 0 and saved["versions"]["numpyro"] and saved["settings"]["n_kept"] == 9
    assert saved["samplers"]["gridwalk"]["parameters"] == res["parameters"]


def test_same_seed_same_ranks_other_seed_other_ranks(reference, tmp_path, qtables):
    out, _ = reference
    _run(tmp_path / "again", qtables)
    pd.testing.assert_frame_equal(_ranks(tmp_path / "again"), _ranks(out))
    _run(tmp_path / "other", qtables, seed=1)
    assert not _ranks(tmp_path / "other").equals(_ranks(out))


def test_an_interrupted_run_resumes_where_it_stopped(reference, tmp_path, qtables, monkeypatch):
    out, _ = reference
    real = cal._single_subject
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        sampler = real(*args, **kwargs)

        def run(rng, fit_seed):
            calls["n"] += 1
            if calls["n"] == 4:
                raise KeyboardInterrupt
            return sampler.run(rng, fit_seed)

        return sampler._replace(run=run)

    monkeypatch.setattr(cal, "_single_subject", interrupted)
    folder = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        _run(folder, qtables)
    # three complete simulations are on disk, nothing half-written, no report yet
    assert list(cal.read_ranks(folder, "gridwalk")["simulation"]) == [0, 1, 2]
    assert sorted(p.name for p in folder.iterdir()) == ["gridwalk_ranks.csv", "settings.json"]
    monkeypatch.setattr(cal, "_single_subject", real)
    calls["n"] = 0
    report = _run(folder, qtables)
    pd.testing.assert_frame_equal(_ranks(folder), _ranks(out))
    assert report["samplers"]["gridwalk"]["n_simulations"] == 8
    # a larger run extends the recorded one
    more = _run(folder, qtables, settings=dataclasses.replace(TINY, simulations=10))
    assert more["samplers"]["gridwalk"]["n_simulations"] == 10
    pd.testing.assert_frame_equal(_ranks(folder).iloc[:8], _ranks(out))


def test_a_crash_while_saving_keeps_the_previous_file(tmp_path, qtables, monkeypatch):
    folder = tmp_path / "crash"
    _run(folder, qtables, settings=dataclasses.replace(TINY, simulations=3))
    before = (folder / "gridwalk_ranks.csv").read_bytes()
    real = pd.DataFrame.to_csv

    def half_written(self, path, *args, **kwargs):
        real(self.iloc[: len(self) // 2], path, *args, **kwargs)
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", half_written)
    with pytest.raises(OSError, match="disk full"):
        _run(folder, qtables, settings=dataclasses.replace(TINY, simulations=5))
    assert (folder / "gridwalk_ranks.csv").read_bytes() == before
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]  # no temporary files


def test_other_settings_in_the_same_folder_are_refused(reference, qtables):
    out, _ = reference
    with pytest.raises(InputError, match="other settings \\(n_kept\\)"):
        _run(out, qtables, settings=dataclasses.replace(TINY, n_kept=19, bins=5))
    with pytest.raises(InputError, match="other settings \\(seed\\)"):
        _run(out, qtables, seed=3)


def test_gamma_free_sampler_ranks_weights_and_gammas(tmp_path, qtables):
    """A tiny run of ``nuts-gamma-free``: prior γ in range, ranks for w and γ."""
    settings = dataclasses.replace(TINY, simulations=3, warmup=100, max_thin=4)
    report = _run(tmp_path, qtables, settings=settings, samplers=["nuts-gamma-free"])
    table = cal.read_ranks(tmp_path, "nuts-gamma-free")
    params = [f"{k}_{m}" for k in ("w", "gamma") for m in ("target", "obstacle", "walkway")]
    assert set(report["samplers"]["nuts-gamma-free"]["parameters"]) == set(params)
    assert list(table["simulation"]) == [0, 1, 2]
    for p in params:
        assert table[f"rank_{p}"].between(0, settings.n_kept).all()
    truth_gamma = table[[f"truth_{p}" for p in params[3:]]].to_numpy()
    assert np.all((truth_gamma >= 0.5) & (truth_gamma <= 0.99))
    assert truth_gamma.std() > 0  # drawn, not fixed
    np.testing.assert_allclose(table[[f"truth_{p}" for p in params[:3]]].sum(axis=1), 1.0)


def test_sparse_laplace_sampler_ranks_weights_and_eta(tmp_path, qtables):
    """Two tiny simulations of ``sparse-laplace`` (a 3.3 Hz recording each, fitted by
    ``fit_sparse``): prior weights and η, ranks of the independent Laplace draws (stride 1,
    no divergences), the coverage of the 94 % intervals reported; not in the default set."""
    assert "sparse-laplace" not in cal.DEFAULT_SAMPLERS
    settings = dataclasses.replace(TINY, sparse_simulations=2, sparse_steps=60)
    report = _run(tmp_path, qtables, settings=settings, samplers=["sparse-laplace"])
    res = report["samplers"]["sparse-laplace"]
    params = ["w_target", "w_obstacle", "w_walkway", "eta"]
    assert list(res["parameters"]) == params and set(res["coverage_94"]) == set(params)
    table = cal.read_ranks(tmp_path, "sparse-laplace")
    assert list(table["simulation"]) == [0, 1]
    assert (table["stride"] == 1).all() and table["divergences"].isna().all()
    for p in params:
        assert table[f"rank_{p}"].between(0, settings.n_kept).all()
    np.testing.assert_allclose(table[[f"truth_{p}" for p in params[:3]]].sum(axis=1), 1.0)
    assert table["truth_eta"].nunique() == 2 and (table["truth_eta"] > 0).all()
    inside = ((table[[f"rank_{p}" for p in params]] + 0.5) / (settings.n_kept + 1)).apply(
        lambda u: ((u > 0.03) & (u < 0.97)).mean()
    )
    assert res["coverage_94"] == pytest.approx({p: inside[f"rank_{p}"] for p in params})


def test_bad_settings_and_samplers():
    with pytest.raises(InputError, match="must divide"):
        dataclasses.replace(TINY, bins=3)
    with pytest.raises(InputError, match="unknown sampler 'bogus'"):
        cal.calibrate("unused", samplers=["bogus"])


def test_cli(tmp_path, capsys):
    out = tmp_path / "cli"
    code = main(
        ["calibrate", "--quick", "--samplers", "gridwalk", "--sims", "4", "--out", str(out)]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "gridwalk" in captured.out and "adjusted p" in captured.out
    report = json.loads((out / "calibration.json").read_text())
    assert report["samplers"]["gridwalk"]["n_simulations"] == 4
    assert report["settings"]["n_kept"] == cal.QUICK.n_kept
    assert main(["calibrate", "--samplers", "nuts,bogus", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown sampler 'bogus'" in err


# ------------------------------------------------------------------------------- slow tier


@pytest.mark.slow
def test_quick_calibration_is_uniform_for_every_sampler(tmp_path, qtables):
    """The acceptance test: no sampler's ranks are rejected as non-uniform at 1 %."""
    report = cal.calibrate(
        tmp_path, settings=cal.QUICK, samplers=cal.SAMPLERS, qtables=qtables, progress=False
    )
    assert set(report["samplers"]) == set(cal.SAMPLERS)
    assert {"nuts-gamma-free", "sparse-laplace", "sparse-nuts"} <= set(report["samplers"])
    for name, res in report["samplers"].items():
        assert res["n_simulations"] == cal.QUICK.simulations_of(name)
        assert res["n_failed"] == 0, name
        if name == "sparse-laplace":
            # not calibrated (docs/calibration.md, "Sparse recordings"): its 94 % intervals
            # cover the truth less often than that, η's least (0.78 at this size, 0.87 at
            # full size); a check that it stays near what the docs say
            assert min(res["coverage_94"].values()) >= 0.7, res["coverage_94"]
            continue
        assert res["adjusted_p"] >= 0.01, (name, res["parameters"])


@pytest.mark.slow
def test_a_miscalibrated_sampler_is_caught(tmp_path, qtables, monkeypatch):
    """Data simulated with three times the eta the fit assumes: the ranks are not uniform."""
    real = cal._softmax_actions
    monkeypatch.setattr(cal, "_softmax_actions", lambda rng, F, w, eta: real(rng, F, w, 3 * eta))
    report = cal.calibrate(
        tmp_path, settings=cal.QUICK, samplers=["nuts"], qtables=qtables, progress=False
    )
    assert report["samplers"]["nuts"]["adjusted_p"] < 0.01, report["samplers"]["nuts"]
