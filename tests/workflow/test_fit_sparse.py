"""Fitting sparse recordings with the decisions between samples summed out
(workflow/sparse.py, ``bayes-modirl fit-sparse``): recovery against the exact walk, the
step count, the gait, input errors, the CLI's outputs and the saved fit."""

import json

import numpy as np
import pandas as pd
import pytest

import bayes_modirl as bm
from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.encode import encode_files
from bayes_modirl.workflow.fit import fit
from bayes_modirl.workflow.simulate import simulate_study, tracker_recording, write_study
from bayes_modirl.workflow.sparse import fit_sparse, sparse_trials
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.tracker import Tracker, record

CFG = WorldConfig()
QUIET = Tracker(rate_hz=3.3, sway_m=0.0, noise_m=0.0)


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=2, qtables=qtables)


def test_sparse_fit_recovers_eta_where_arc_length_encoding_does_not(study, qtables, tmp_path):
    """3.3 Hz without sway: the summed-out likelihood's η is near the exact walk's
    (maximum likelihood on both), while resampling by arc length loses a third of it."""
    rec = tracker_recording(study, Tracker(rate_hz=3.3, sway_m=0.0), seed=2)
    offsets = list(study.episodes.heading[:, 0])
    sparse = fit_sparse(
        rec,
        study.layout,
        method="mle",
        qtables=qtables,
        position="sample",
        sigma=0.01,
        sway=False,
        action_bias=False,
        offsets=offsets,
    )
    exact = fit(study.steps, method="mle", qtables=qtables, action_bias=False).fits[0].summary
    assert len(sparse.fits) == 1 and sparse.method == "sparse-mle"
    sparse = sparse.fits[0].summary
    ratio = sparse["eta"]["mean"] / exact["eta"]["mean"]
    assert 0.8 < ratio < 1.2
    w_exact = np.array(exact["weights"]["mean"])
    assert np.max(np.abs(np.array(sparse["weights"]["mean"]) - w_exact)) < 0.1
    assert [tr["n_steps"] for tr in sparse["trials"]] == pytest.approx([300, 300], rel=0.05)
    write_study(study, tmp_path)
    rec.to_csv(tmp_path / "rec.csv", index=False)
    arc, _ = encode_files(tmp_path / "rec.csv", tmp_path / "layout.csv")
    resampled = fit(arc, method="mle", qtables=qtables, action_bias=False).fits[0].summary
    assert resampled["eta"]["mean"] / exact["eta"]["mean"] < 0.8
    # on each trial left out, the modules (η = 30) predict the samples far better than
    # the walker's action preferences alone, which beat uniform actions
    held = sparse["fit_quality"]["heldout"]
    assert held["n_folds"] == 2 and "2-fold" in held["method"]
    assert held["difference"] > 4 * held["difference_se"] > 0
    assert held["difference"] == pytest.approx(
        held["log_score_per_step"] - held["bias_only_log_score_per_step"]
    )
    assert held["bias_only_log_score_per_step"] > held["uniform_log_score"]
    assert held["log_score_per_step"] < sparse["fit_quality"]["log_score_per_interval"]
    assert not any("held-out" in w for w in sparse["diagnostics"]["warnings"])


def test_the_heldout_check_warns_when_the_modules_explain_nothing(qtables):
    """A walker who hardly looks at the modules (η = 0.3) and keeps to its own action
    preferences: on held-out trials the model is within 2 standard errors of the
    preferences alone, and the fit says so (maximum likelihood, every interval started at
    its sample, the offsets and counts known)."""
    study = simulate_study(
        [0.5, 0.3, 0.2], 0.3, n_trials=3, n_steps=100, seed=4, qtables=qtables,
        action_bias=[1.0, 0.0, 1.5, 0.0, -2.5],
    )  # fmt: skip
    rec = tracker_recording(study, Tracker(rate_hz=3.3, sway_m=0.0), seed=4)
    with pytest.warns(UserWarning, match="no better than the person's own action preferences"):
        result = fit_sparse(
            rec, study.layout, method="mle", qtables=qtables, position="sample", sigma=0.01,
            offsets=list(study.episodes.heading[:, 0]), n_steps=[100, 100, 100],
        )  # fmt: skip
    f = result.fits[0].summary
    held = f["fit_quality"]["heldout"]
    assert abs(held["difference"]) < 2 * held["difference_se"]
    assert held["bias_only_log_score_per_step"] > held["uniform_log_score"]
    assert any("held-out" in w for w in f["diagnostics"]["warnings"])


# in the slow tier; the profile runs by default, in the fast tier in
# test_sparse_fit_recovers_eta_where_arc_length_encoding_does_not (counts within 5 %)
@pytest.mark.slow
def test_the_step_count_profile_finds_the_walks_count(study, qtables):
    """3.3 Hz without sway: the smoothed path misses the zigzag of the walker's turns and
    is short by more than 1.5 % of the walk's 300 steps; the likelihood's profile over
    one step ratio for both trials comes within 1 % of them (with the offsets known)."""
    rec = tracker_recording(study, Tracker(rate_hz=3.3, sway_m=0.0), seed=2)
    offsets = list(study.episodes.heading[:, 0])
    spline = fit_sparse(
        rec, study.layout, method="mle", qtables=qtables, position="sample", sigma=0.01,
        action_bias=False, offsets=offsets, profile_steps=False,
    )  # fmt: skip
    profiled = fit_sparse(
        rec, study.layout, method="mle", qtables=qtables, position="sample", sigma=0.01,
        action_bias=False, offsets=offsets,
    )  # fmt: skip
    spline, profiled = spline.fits[0].summary, profiled.fits[0].summary
    before = np.array([tr["n_steps"] for tr in spline["trials"]])
    after = np.array([tr["n_steps"] for tr in profiled["trials"]])
    assert np.all(before < 0.985 * 300)
    assert np.all(np.abs(after - 300) <= 3)
    ratio = profiled["step_ratio"]
    assert spline["step_ratio"] is None and ratio > 1.01
    paths = [tr.path_steps for tr in sparse_trials(rec, study.layout, CFG)]
    assert after.tolist() == [round(ratio * n) for n in paths]
    assert profiled["log_likelihood"] > spline["log_likelihood"]
    known = fit_sparse(
        rec, study.layout, method="mle", qtables=qtables, position="sample", sigma=0.01,
        action_bias=False, offsets=offsets, n_steps=[300, 301],
    )  # fmt: skip
    assert [tr["n_steps"] for tr in known.fits[0].summary["trials"]] == [300, 301]


def test_sparse_fit_input_errors(study, qtables):
    rec = tracker_recording(study, QUIET, seed=2)
    with pytest.raises(InputError, match="'t' column"):
        fit_sparse(rec.drop(columns="t"), study.layout, qtables=qtables)
    with pytest.raises(InputError, match="method"):
        fit_sparse(rec, study.layout, method="gridwalk", qtables=qtables)
    with pytest.raises(InputError, match="position"):
        fit_sparse(rec, study.layout, position="head", qtables=qtables)
    with pytest.raises(InputError, match="isotropic"):
        fit_sparse(rec, study.layout, sigma=(0.01, 0.03), qtables=qtables)
    with pytest.raises(InputError, match="position='sample'"):
        fit_sparse(rec, study.layout, sway=True, qtables=qtables)
    with pytest.raises(InputError, match="sigma must be"):
        fit_sparse(rec, study.layout, sigma="big", qtables=qtables)
    with pytest.raises(InputError, match="offsets"):
        fit_sparse(rec, study.layout, method="mle", qtables=qtables, offsets=[0.0])
    with pytest.raises(InputError, match="n_steps"):
        fit_sparse(rec, study.layout, method="mle", qtables=qtables, n_steps=[300])
    with pytest.raises(InputError, match="no layout"):
        fit_sparse(rec.assign(trial=rec["trial"].astype(str) + "x"), study.layout, qtables=qtables)
    with pytest.raises(InputError, match=r"unknown option.*draw.*the options are sigma"):
        fit_sparse(rec, study.layout, qtables=qtables, draw=100)


def test_sparse_fit_bad_recordings_name_the_file_trial_and_line(study, qtables, tmp_path):
    """Times that go backwards, a trial of two samples, a layout without a kind that a
    module looks at: one error each, naming the file, the trial and the line; the fit
    writes nothing."""
    rec = tracker_recording(study, QUIET, seed=2)
    layout = tmp_path / "layout.csv"
    study.layout.to_csv(layout, index=False)

    def error(table, lay=layout):
        path = tmp_path / "rec.csv"
        table.to_csv(path, index=False)
        out = tmp_path / "fit"
        code = main(["fit-sparse", str(path), str(lay), "--method", "mle", "--out", str(out)])
        assert code == 2 and not out.exists()
        with pytest.raises(InputError) as e:
            fit_sparse(path, lay, method="mle", qtables=qtables)
        return str(e.value)

    back = rec.copy()
    back.loc[5, "t"] = back.loc[3, "t"]  # row 5 of the table: line 7 of the file
    msg = error(back)
    assert "rec.csv" in msg and "trial 1" in msg and "line 7" in msg and "not after" in msg
    first = rec["trial"] == rec["trial"].iloc[0]
    short = rec[~first | (first & (rec.index < 2))].reset_index(drop=True)
    msg = error(short)
    assert "trial 1" in msg and "2 samples" in msg and "at least 3" in msg
    no_obstacles = tmp_path / "no_obstacles.csv"
    study.layout[study.layout["kind"] != "obstacle"].to_csv(no_obstacles, index=False)
    msg = error(rec, no_obstacles)
    assert "no_obstacles.csv" in msg and "'obstacle'" in msg


def _cli(capsys, *argv: str) -> tuple[str, str]:
    """Run ``bayes-modirl argv...`` in this process; its exit status must be 0. Returns
    what it printed to stdout and stderr."""
    capsys.readouterr()
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert code == 0, err
    return out, err


def test_fit_sparse_cli_writes_the_fit_per_subject(tmp_path, qtables, capsys):
    """Two subjects, one short trial each, ``--json --out DIR`` as with ``fit``: the JSON
    has the fit schema (``fit_quality``, ``diagnostics``) and the sparse fields of the
    subject fitted, and why the other was not; ``DIR`` holds the NetCDF file, summary.csv
    and fit.json, and ``load_fit(DIR)`` gives the JSON's numbers back."""
    study = simulate_study(
        [0.5, 0.3, 0.2], 30.0, n_subjects=2, n_trials=1, n_steps=60, seed=5, qtables=qtables
    )
    write_study(study, tmp_path)
    rec = tracker_recording(study, Tracker(rate_hz=3.3), seed=5)
    rec.to_csv(tmp_path / "rec.csv", index=False)
    out = tmp_path / "fit"
    stdout, stderr = _cli(
        capsys, "fit-sparse", str(tmp_path / "rec.csv"), str(tmp_path / "layout.csv"),
        "--method", "mle", "--json", "--out", str(out),
    )  # fmt: skip
    result = json.loads(stdout)
    assert result["method"] == "sparse-mle" and result["world"]["step_length"] == 0.133
    assert result == json.loads((out / "fit.json").read_text())
    # S01's one 6-second trial fixes the walker's speed poorly: the count found leaves its
    # samples to a tracker noise of centimetres, and the fit says so instead of returning
    # numbers (with its 60 steps known it fits, with a noise of 4 mm)
    (s01,) = result["not_fitted"]
    assert set(s01) == {"subject", "error", "seconds"} and s01["subject"] == "S01"
    # (found by the reach check at a noise of centimetres, or earlier, when no interval is
    # reached at all along the filtered body)
    assert "tracker noise" in s01["error"] or "no interval" in s01["error"]
    assert "the step count may not" in s01["error"]
    assert "subject S01: not fitted: " in stderr
    (f,) = result["fits"]
    assert f["subject"] == "S02"
    assert np.isclose(sum(f["weights"]["mean"]), 1.0)
    assert f["eta"]["mean"] > 0 and f["beta"] == pytest.approx(
        [f["eta"]["mean"] * w for w in f["weights"]["mean"]], rel=1e-5
    )
    q = f["fit_quality"]
    assert q["unit"] == "sample interval"
    assert q["uniform_log_score_per_interval"] < q["bias_only_log_score_per_interval"]
    assert q["bias_only_log_score_per_interval"] < q["log_score_per_interval"]
    assert q["log_score_per_interval"] == pytest.approx(f["log_likelihood"] / f["n_intervals"])
    assert set(f["diagnostics"]) == {
        "r_hat_max", "ess_bulk_min", "ess_tail_min", "divergences", "warnings"
    }  # fmt: skip
    (trial,) = f["trials"]
    assert 0 <= trial["offset_deg"] < 15
    # the offsets summed over in the final fit, the reported one the most probable
    mix, prob = trial["offsets_deg"], trial["offset_probability"]
    assert 1 <= len(mix) <= 4 and len(prob) == len(mix)
    assert np.isclose(sum(prob), 1.0) and trial["offset_deg"] == mix[int(np.argmax(prob))]
    # the body hidden (the default): the count from one walking speed, profiled
    # within 0.98-1.06 of the smoothed path's, then up to 2 steps either side
    assert f["position"] == "hidden" and 0.5 < f["gait_hz"] < 1.5
    assert 0.98 * (1 - 2 / 58) < f["step_ratio"] < 1.06 * (1 + 2 / 62)
    assert f["speed_m_s"] == pytest.approx(trial["n_steps"] * 0.133 / 6.0, rel=1e-6)
    # the saved fit
    assert sorted(p.name for p in out.iterdir()) == ["fit.json", "fit_S02.nc", "summary.csv"]
    back = bm.load_fit(out)
    assert back.to_json()["fits"] == result["fits"]
    assert back.not_fitted == result["not_fitted"]
    table = back.summary()
    assert table["mean"].tolist() == pytest.approx(f["weights"]["mean"])
    assert table["n_intervals"].tolist() == [f["n_intervals"]] * 3
    saved = pd.read_csv(out / "summary.csv")
    assert saved["mean"].tolist() == pytest.approx(f["weights"]["mean"])


def test_the_gait_sway_is_found_and_taken_off(study, qtables):
    """A 3.3 Hz recording with sway 2.5 cm at 0.9 Hz: the likelihood finds the frequency,
    and the samples it leaves lie nearer the walker's body path than the recorded ones."""
    import dataclasses

    from bayes_modirl.inference.sparse_profiles import estimate_sway
    from bayes_modirl.inference.sparse_trial import SparseTrial
    from bayes_modirl.world.kinematics import path_steps
    from bayes_modirl.world.sparse import WorldCandidates

    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(8))
    trial = SparseTrial.new("S01", "1", t, y, study.layouts[0], path_steps(t, y, CFG.step_length))
    trial = dataclasses.replace(trial, offset=float(ep.heading[0, 0]))
    est = {"w": np.array([0.5, 0.3, 0.2]), "eta": 30.0, "action_bias": None}
    found = estimate_sway(trial, WorldCandidates(CFG, qtables), est)
    amplitude, frequency = found.sway
    assert frequency == pytest.approx(0.9, abs=0.03)
    assert 0.01 < amplitude < 0.035
    # the walker's body at the sample times (it walks straight between its step positions)
    u = np.minimum(t / 0.1, 300 - 1e-9)
    k = u.astype(int)
    body = ep.xy[0][k] + (u - k)[:, None] * (ep.xy[0][k + 1] - ep.xy[0][k])
    before = np.sqrt(np.mean(np.sum((y - body) ** 2, axis=1)))
    after = np.sqrt(np.mean(np.sum((np.asarray(found.xy) - body) ** 2, axis=1)))
    assert before > 0.015  # the sway's rms, 1.8 cm
    assert after < 0.6 * before


def test_fit_sparse_posterior_summary(qtables, tmp_path, capsys):
    """NUTS on one short recording, by ``bayes-modirl fit-sparse``: weights on the simplex
    with their HDI around the mean, η, the action bias and σ summarised, sampler
    diagnostics reported."""
    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=1, n_steps=90, seed=7, qtables=qtables)
    write_study(study, tmp_path)
    tracker_recording(study, Tracker(rate_hz=3.3), seed=7).to_csv(tmp_path / "rec.csv", index=False)
    out = tmp_path / "fit"
    _cli(
        capsys, "fit-sparse", str(tmp_path / "rec.csv"), str(tmp_path / "layout.csv"),
        "--method", "nuts", "--position", "sample",
        "--draws", "60", "--warmup", "60", "--seed", "1", "--out", str(out),
    )  # fmt: skip
    result = json.loads((out / "fit.json").read_text())
    assert result["method"] == "sparse-nuts"
    (f,) = result["fits"]
    w = f["weights"]
    assert np.isclose(sum(w["mean"]), 1.0, atol=1e-6)
    bounds = zip(w["hdi_low"], w["mean"], w["hdi_high"], strict=True)
    assert all(lo <= m <= hi for lo, m, hi in bounds)
    assert all(s > 0 for s in w["sd"])
    assert f["eta"]["hdi_low"] < f["eta"]["mean"] < f["eta"]["hdi_high"]
    assert len(f["action_bias"]["mean"]) == 5
    assert np.isclose(sum(f["action_bias"]["mean"]), 0.0, atol=1e-5)
    assert f["sigma"] == {"mean": 0.035}
    d = f["diagnostics"]
    assert d["r_hat_max"] is not None and d["divergences"] is not None
    tree = bm.load_fit(out).fits[0].datatree
    assert dict(tree["posterior"].dataset.sizes) == {
        "chain": 2,
        "draw": 60,
        "module": 3,
        "action": 5,
    }


@pytest.mark.parametrize(
    ("text", "message"),
    [("1,2,3", "ALONG,ACROSS"), ("0.01,-1", "positive"), ("x", "expected a number")],
)
def test_fit_sparse_cli_rejects_a_bad_sigma(text, message, tmp_path, capsys):
    args = ["fit-sparse", str(tmp_path / "r.csv"), str(tmp_path / "l.csv"), "--sigma", text]
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_fit_sparse_cli_sigma_along_and_across():
    from bayes_modirl.workflow.cli import _spread

    assert _spread("0.01,0.035") == (0.01, 0.035)
    assert _spread("0.02") == 0.02


@pytest.mark.slow  # two hidden-body fits of 2 x 300 steps (about 2 minutes)
def test_the_body_and_gait_hidden(study, qtables):
    """A 3.3 Hz recording with sway 2.5 cm at 0.9 Hz and 3 mm noise, fitted with the body
    and the gait hidden (the default; Laplace draws; offsets and counts known): the gait
    frequency is found, the noise comes out at millimetres (not the sway's centimetres),
    and the weights and η lie nearer the exact walk's than with every interval started at
    its recorded sample; the summary has its intervals."""
    import warnings

    rec = tracker_recording(study, Tracker(rate_hz=3.3), seed=2)
    known = {"offsets": list(study.episodes.heading[:, 0]), "n_steps": [300, 300]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fits = {
            "hidden": fit_sparse(rec, study.layout, qtables=qtables, **known),
            "sample": fit_sparse(
                rec, study.layout, method="mle", position="sample", qtables=qtables, **known
            ),
            "exact": fit(study.steps, method="mle", qtables=qtables),
        }
    fits = json.loads(json.dumps({k: f.fits[0].summary for k, f in fits.items()}, default=float))
    hidden, sample, exact = fits["hidden"], fits["sample"], fits["exact"]
    assert hidden["position"] == "hidden" and sample["gait_hz"] is None
    assert hidden["gait_hz"] == pytest.approx(0.9, abs=0.03)
    assert 0.002 < hidden["sigma"]["mean"] < 0.008
    w_exact = np.array(exact["weights"]["mean"])
    errors = {k: np.abs(np.array(f["weights"]["mean"]) - w_exact).max() for k, f in fits.items()}
    assert errors["hidden"] < min(0.08, errors["sample"])
    eta = {k: fits[k]["eta"]["mean"] / exact["eta"]["mean"] for k in ("hidden", "sample")}
    assert abs(eta["hidden"] - 1) < min(0.2, abs(eta["sample"] - 1))
    w = hidden["weights"]
    bounds = zip(w["hdi_low"], w["mean"], w["hdi_high"], strict=True)
    assert all(lo < m < hi for lo, m, hi in bounds)
    assert hidden["sigma"]["hdi_low"] < hidden["sigma"]["mean"] < hidden["sigma"]["hdi_high"]
    # the Laplace approximation's draws are independent: no sampler diagnostics
    d = hidden["diagnostics"]
    assert d["r_hat_max"] is None and d["divergences"] is None
    assert np.isfinite(hidden["log_likelihood"])


def test_fit_sparse_resumes_from_its_checkpoints(qtables, tmp_path, monkeypatch):
    """Each walker's fit is written to the checkpoint folder as it finishes; a second run
    reads it back instead of fitting again (the estimator is not called) and gives the
    same summary."""
    import bayes_modirl.workflow.sparse as sparse

    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=1, n_steps=60, seed=3, qtables=qtables)
    rec = tracker_recording(study, QUIET, seed=3)
    kw = {"method": "mle", "position": "sample", "qtables": qtables, "checkpoint": tmp_path}
    first = fit_sparse(rec, study.layout, **kw)
    (saved,) = (tmp_path / ".partial").glob("fit_S01-*.nc")
    assert saved.with_suffix(".json").is_file()

    def refuse(*args, **kwargs):
        raise AssertionError("fitted again")

    monkeypatch.setattr(sparse, "fit_walker", refuse)
    again = fit_sparse(rec, study.layout, **kw)
    assert again.to_json()["fits"] == first.to_json()["fits"]
    # another setting is another fit
    with pytest.raises(AssertionError, match="fitted again"):
        fit_sparse(rec, study.layout, **{**kw, "alpha": 2.0})
