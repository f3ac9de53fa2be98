"""Sparse fits on recordings built to share the real VR recordings' features
(docs/real_recordings.md): slow walkers (0.67 m/s, samples 0.2 m apart), a 0.5 Hz gait,
turns beyond the action set (walked with ±25°/±50°, fitted with the default ±15°/±30°),
weights near the simplex's boundary, short trials; and one walker who stands still in a
trial, which no sequence of the world's actions explains."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.workflow.simulate import simulate_study, tracker_recording
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.qtables import load_qtables
from bayes_modirl.world.tracker import Tracker

LAB = Tracker(rate_hz=3.3, sway_hz=0.5)
WIDE = WorldConfig(turns_deg=(-50, -25, 0, 25, 50), mc_samples=400)


def _pause(rec: pd.DataFrame, trial: str, at: int, samples: int) -> pd.DataFrame:
    """The walker stands still in ``trial`` for ``samples`` samples after sample ``at``
    (its position then, with the tracker's noise), the rest of the trial later by as much."""
    rng = np.random.default_rng(1)
    rec = rec.assign(trial=rec["trial"].astype(str))
    g = rec[rec["trial"] == trial].reset_index(drop=True)
    dt = float(np.median(np.diff(g["t"])))
    still = pd.DataFrame(
        {
            "subject": g["subject"].iloc[0],
            "trial": trial,
            "t": g["t"].iloc[at] + dt * np.arange(1, samples + 1),
            "x": g["x"].iloc[at] + rng.normal(0, 0.003, samples),
            "y": g["y"].iloc[at] + rng.normal(0, 0.003, samples),
        }
    )
    after = g.iloc[at + 1 :].assign(t=g["t"].iloc[at + 1 :] + samples * dt)
    paused = pd.concat([g.iloc[: at + 1], still, after], ignore_index=True)
    return pd.concat([rec[rec["trial"] != trial], paused], ignore_index=True)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """Two walkers of two 70-step trials each on the path (w = 0.02, 0.03, 0.95; η = 7);
    the second stands still for 3 s in its second trial."""
    q = load_qtables(WIDE)
    folder = tmp_path_factory.mktemp("lab")
    tables, layouts = [], []
    for k, subject in enumerate(("P1", "P2")):
        study = simulate_study([0.02, 0.03, 0.95], 7.0, n_trials=2, n_steps=70, seed=11 + k,
                               qtables=q)  # fmt: skip
        rec = tracker_recording(study, LAB, seed=k, step_seconds=0.2).assign(subject=subject)
        if subject == "P2":
            rec = _pause(rec, "2", at=12, samples=10)
        tables.append(rec)
        layouts.append(study.layout.assign(subject=subject))
    pd.concat(tables).to_csv(folder / "trajectories.csv", index=False)
    pd.concat(layouts).to_csv(folder / "layout.csv", index=False)
    return folder


def test_the_recordings_have_the_real_ones_features(lab):
    rec = pd.read_csv(lab / "trajectories.csv")
    walk = rec[rec["subject"] == "P1"]
    for _, g in walk.groupby("trial"):
        step = np.hypot(*np.diff(g[["x", "y"]].to_numpy(), axis=0).T)
        assert np.median(np.diff(g["t"])) == pytest.approx(0.3, rel=0.05)
        assert np.median(step) == pytest.approx(0.2, rel=0.15)  # 0.67 m/s


@pytest.mark.slow
def test_a_walker_the_world_cannot_explain_is_reported_and_the_other_fitted(lab):
    """`fit-sparse` (Laplace, the default) in a process of its own: P1 is fitted, with its
    weights on the simplex; P2's standing still is found and named (its trial, what
    would explain it), no numbers are returned for P2, and the run goes on. About 4
    minutes on 2 cores, so in the slow tier (`make test-slow`); the fast tier has the
    same reporting through the CLI (tests/workflow/test_fit_sparse.py, a short walker) and the
    messages' diagnoses below."""
    out = lab / "fit"
    r = subprocess.run(
        [sys.executable, "-m", "bayes_modirl", "fit-sparse", str(lab / "trajectories.csv"),
         str(lab / "layout.csv"), "--out", str(out)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads((out / "fit.json").read_text())
    (p1,), (p2,) = result["fits"], result["not_fitted"]
    assert p1["subject"] == "P1" and p2["subject"] == "P2"
    w = p1["weights"]
    assert np.isclose(sum(w["mean"]), 1.0, atol=1e-5)
    bounds = zip(w["hdi_low"], w["mean"], w["hdi_high"], strict=True)
    assert all(lo <= m <= hi for lo, m, hi in bounds)
    assert all(0 <= tr["unreached"] <= 0.05 for tr in p1["trials"])
    assert "weights" not in p2 and "trial 2" in p2["error"]
    assert "trial 1:" not in p2["error"]
    assert "sd from every sequence of the world's actions" in p2["error"]
    assert "stops or changes speed" in p2["error"]
    assert "subject P2: not fitted: " in r.stdout


def _trial(xy: np.ndarray, name: str = "3"):
    from bayes_modirl.inference.sparse_trial import SparseTrial
    from bayes_modirl.world.kinematics import path_steps

    t = 0.3 * np.arange(len(xy))
    return SparseTrial.new("P9", name, t, xy, None, path_steps(t, xy, 0.133))


def _message(tr, reach, typical: float) -> str:
    from bayes_modirl.inference.sparse_reach import UnexplainedTrials
    from bayes_modirl.workflow.sparse import _advice

    return _advice(UnexplainedTrials([(tr, reach)], [tr], typical, None), WorldConfig())


def test_the_message_names_a_stop_when_the_samples_stand_still():
    from bayes_modirl.inference.sparse_reach import Reach

    x = np.concatenate([0.2 * np.arange(20), np.full(10, 3.8), 3.8 + 0.2 * np.arange(1, 21)])
    tr = _trial(np.stack([x, np.zeros_like(x)], axis=1))
    still = np.zeros(len(x) - 1, bool)
    still[19:29] = True
    msg = _message(tr, Reach(still, len(still), 7.0, -40.0), -40.0)
    assert msg.startswith("trial 3: 10 of 49 intervals (20%)")
    assert "stops or changes speed" in msg and "turns_deg" not in msg


def test_the_message_suggests_larger_turns_when_the_path_turns_beyond_them():
    from bayes_modirl.inference.sparse_reach import Reach

    heading = np.deg2rad(np.where(np.arange(60) % 2, 30.0, -30.0))  # ±60° each sample
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(0.2 * np.stack([np.cos(heading),
                         np.sin(heading)], axis=1), axis=0)])  # fmt: skip
    tr = _trial(xy)
    miss = np.ones(len(xy) - 1, bool)
    msg = _message(tr, Reach(miss, len(miss), 9.0, -30.0), -30.0)
    assert "larger turns would explain them" in msg
    suggested = [float(v) for v in msg.split("turns_deg = [")[1].split("]")[0].split(",")]
    assert max(suggested) == pytest.approx(60.0) and len(suggested) == 5
