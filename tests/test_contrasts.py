"""Group contrasts of a hierarchical fit in the JSON, ``summary.csv``, the printout, reloads."""

import contextlib
import io
import json

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import StudyFit, fit, load_fit
from bayes_modirl.workflow.simulate import simulate_study, write_study

MODULES = ["target", "obstacle", "walkway"]
# the groups differ clearly in the obstacle weight only
GROUP_W = {"A": [0.3, 0.6, 0.1], "B": [0.3, 0.1, 0.6]}
SUBJECTS = {"S01": "A", "S02": "A", "S03": "A", "S04": "B", "S05": "B", "S06": "B"}
# short chains, on purpose: their sampler warnings are not what these tests are about
pytestmark = pytest.mark.filterwarnings("ignore::bayes_modirl.inference.SamplerWarning")
FIELDS = {"contrast", "module", "mean", "sd", "hdi_low", "hdi_high", "p_greater_than_zero"}


@pytest.fixture(scope="module")
def saved(qtables, tmp_path_factory):
    """A two-group study fitted by ``bayes-modirl fit --hierarchical --json --out``: the
    folders, the printed JSON and the saved DataTree's draws of ``w_diff``."""
    folder = tmp_path_factory.mktemp("contrasts")
    w = np.array([GROUP_W[g] for g in SUBJECTS.values()])
    study = simulate_study(w, 30.0, n_subjects=6, n_trials=1, n_steps=200, seed=5, qtables=qtables)
    write_study(study, folder)
    pd.DataFrame({"subject": list(SUBJECTS), "group": list(SUBJECTS.values())}).to_csv(
        folder / "subjects.csv", index=False
    )
    out = folder / "fit"
    argv = ["fit", str(folder / "steps.csv"), "--hierarchical"]
    argv += ["--groups", str(folder / "subjects.csv"), "--out", str(out), "--json"]
    argv += ["--draws", "150", "--warmup", "150", "--chains", "2", "--seed", "1"]
    buffer = io.StringIO()  # (capsys is per test; the fit is shared by the module's tests)
    with contextlib.redirect_stdout(buffer):
        assert main(argv) == 0
    printed = json.loads(buffer.getvalue())
    with xr.open_datatree(out / "fit.nc", engine="h5netcdf") as tree:
        diff = tree["posterior"].dataset["w_diff"].load()
    return {"folder": folder, "out": out, "json": printed, "w_diff": diff}


def _reference_hdi(x: np.ndarray, prob: float) -> tuple[float, float]:
    """The narrowest interval holding ``floor(prob n)`` + 1 of the sorted draws (NumPy)."""
    x = np.sort(x)
    k = int(np.floor(prob * len(x)))
    i = int(np.argmin(x[k:] - x[: len(x) - k]))
    return x[i], x[i + k]


def test_json_contrasts_are_the_draws_numbers(saved):
    contrasts = saved["json"]["contrasts"]
    diff = saved["w_diff"]
    assert list(diff["contrast"].values) == ["B - A"]
    assert [(c["contrast"], c["module"]) for c in contrasts] == [("B - A", m) for m in MODULES]
    for c in contrasts:
        assert set(c) == FIELDS
        x = diff.sel(contrast=c["contrast"], module=c["module"]).values.ravel()
        assert x.size == 2 * 150
        # float32 draws: sums in another order agree to float32 precision
        assert c["mean"] == pytest.approx(np.mean(x, dtype=np.float64), abs=1e-6)
        assert c["sd"] == pytest.approx(np.std(x, dtype=np.float64), abs=1e-6)
        assert c["p_greater_than_zero"] == pytest.approx(np.mean(x > 0), abs=1e-12)
        low, high = _reference_hdi(x, 0.94)  # the fit's default interval probability
        assert (c["hdi_low"], c["hdi_high"]) == pytest.approx((low, high), abs=1e-12)
    by_module = {c["module"]: c for c in contrasts}
    obstacle = by_module["obstacle"]
    # the obstacle weight is 0.5 lower in B: the posterior says so clearly
    assert obstacle["hdi_high"] < 0 and obstacle["p_greater_than_zero"] < 0.05
    assert by_module["walkway"]["p_greater_than_zero"] > 0.95
    # the contrasts are those of the population weights
    pops = {f["subject"]: f["weights"]["mean"] for f in saved["json"]["fits"]}
    expected = np.subtract(pops["population:B"], pops["population:A"])
    np.testing.assert_allclose([c["mean"] for c in contrasts], expected, atol=1e-6)


def test_fit_json_and_summary_csv_carry_them(saved):
    out = saved["out"]
    assert json.loads((out / "fit.json").read_text())["contrasts"] == saved["json"]["contrasts"]
    table = pd.read_csv(out / "summary.csv")
    rows = table[table["subject"] == "contrast:B - A"]
    assert list(rows["module"]) == MODULES
    for c, (_, row) in zip(saved["json"]["contrasts"], rows.iterrows(), strict=True):
        for k in ("mean", "sd", "hdi_low", "hdi_high", "p_greater_than_zero"):
            assert row[k] == pytest.approx(c[k], rel=1e-12)
        assert pd.isna(row["eta_mean"]) and pd.isna(row["n_steps"])
    # the weights' rows come first, unchanged, with an empty P(> 0)
    fits = table[~table["subject"].str.startswith("contrast:")]
    assert len(fits) == (len(SUBJECTS) + 2) * len(MODULES)
    assert fits["p_greater_than_zero"].isna().all()
    assert table.index[table["subject"].str.startswith("contrast:")].min() == len(fits)


def test_reload_keeps_them(saved):
    back = load_fit(saved["out"])
    assert back.to_json()["contrasts"] == saved["json"]["contrasts"]
    table = back.summary(contrasts=True)
    rows = table[table["subject"].str.startswith("contrast:")]
    saved_rows = pd.read_csv(saved["out"] / "summary.csv").iloc[rows.index]
    np.testing.assert_allclose(
        rows[["mean", "sd", "hdi_low", "hdi_high", "p_greater_than_zero"]].to_numpy(float),
        saved_rows[["mean", "sd", "hdi_low", "hdi_high", "p_greater_than_zero"]].to_numpy(),
        rtol=1e-12,
    )
    narrow = load_fit(saved["out"], ci_prob=0.5)  # the interval follows the reload's ci_prob
    for n, w in zip(narrow.contrasts, back.contrasts, strict=True):
        assert w["hdi_low"] <= n["hdi_low"] <= n["hdi_high"] <= w["hdi_high"]
        assert n["mean"] == w["mean"]


def test_printed_table_shows_them_like_the_demo(saved, monkeypatch, capsys):
    """``fit --hierarchical`` without ``--json`` prints the contrasts with the demo's table
    (the fit itself is the saved one: nothing is sampled again)."""
    import bayes_modirl.workflow.fit as fit_module
    from bayes_modirl.workflow.demo import difference_table

    back = load_fit(saved["out"])
    monkeypatch.setattr(fit_module, "fit", lambda *a, **k: back)
    folder = saved["folder"]
    argv = ["fit", str(folder / "steps.csv"), "--hierarchical"]
    assert main([*argv, "--groups", str(folder / "subjects.csv")]) == 0
    printed = capsys.readouterr().out
    assert "Difference of population weights between groups:" in printed
    table = difference_table(back.datatree)
    assert table in printed and len(table.splitlines()) == len(MODULES)
    obstacle = next(c for c in back.contrasts if c["module"] == "obstacle")
    line = next(s for s in table.splitlines() if "obstacle" in s)
    assert f"{obstacle['mean']:+.3f}" in line and f"{obstacle['hdi_low']:+.3f}" in line
    assert f"P(>0) = {obstacle['p_greater_than_zero']:.3f}" in line


def test_one_group_has_no_contrasts(saved, qtables):
    back = load_fit(saved["out"])
    one = back.datatree.copy()
    one["posterior"] = one["posterior"].dataset.drop_vars(["w_diff", "contrast"])
    from bayes_modirl.inference import summarize_contrasts

    assert summarize_contrasts(one) == []
    plain = StudyFit(back.method, back.modules, back.fits, one)
    assert plain.to_json()["contrasts"] == []
    assert plain.summary(contrasts=True).equals(plain.summary())
    # fits that are not hierarchical say so the same way
    steps = pd.read_csv(saved["folder"] / "steps.csv")
    pooled = fit(steps, method="mle", qtables=qtables)
    assert pooled.to_json()["contrasts"] == []
