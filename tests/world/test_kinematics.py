"""Fitting the model's steps to dense tracker recordings (world/kinematics.py, encode)."""

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.encode import encode_files
from bayes_modirl.workflow.simulate import simulate_study, tracker_recording, write_study
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import wrap_angle
from bayes_modirl.world.kinematics import step_times, track_steps
from bayes_modirl.world.tracker import Tracker, record

CFG = WorldConfig()


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=4, qtables=qtables)


def _true_directions(xy):
    seg = np.diff(xy, axis=0)
    return np.arctan2(seg[:, 1], seg[:, 0])


@pytest.mark.parametrize("rate", [90.0, 120.0])
def test_steps_fitted_to_a_90_hz_recording_are_the_walkers(study, rate):
    """Sway 2.5 cm at 0.9 Hz, 3 mm noise, ±20 % jitter, 1 % lost: the walker's own steps."""
    rng = np.random.default_rng(1)
    for b in range(2):
        xy = study.episodes.xy[b]
        t, rec = record(xy, 0.1, Tracker(rate_hz=rate), rng)
        ts = track_steps(t, rec, CFG)
        assert len(ts.t) == len(xy)  # 300 steps, found from the straight segments
        assert np.allclose(ts.t, np.arange(len(xy)) * 0.1)
        true = _true_directions(xy)
        # every heading change decoded as the walker's action (the first has no heading)
        assert np.mean(ts.actions == study.episodes.actions[b, 1:]) >= 0.995
        err = np.rad2deg(wrap_angle(ts.heading - true))
        assert np.sqrt(np.mean(err**2)) < 1.0  # against ±6° from the sway before
        assert np.sqrt(np.mean(np.sum((ts.points - xy) ** 2, axis=1))) < 0.006
        assert ts.sway == pytest.approx(0.025 / np.sqrt(2), rel=0.15)
        assert ts.sway_hz == pytest.approx(0.9, abs=0.03)


def test_without_sway_little_is_removed(study):
    rng = np.random.default_rng(2)
    xy = study.episodes.xy[0]
    t, rec = record(xy, 0.1, Tracker(sway_m=0.0), rng)
    ts = track_steps(t, rec, CFG)
    assert ts.sway < 0.003
    assert np.mean(ts.actions == study.episodes.actions[0, 1:]) >= 0.995


def test_a_smooth_path_without_steps_keeps_its_heading():
    """A person's arc: no vertices, 4° per step; step count from the path length."""
    rng = np.random.default_rng(3)
    radius, speed = 2.0, 1.2
    t = np.sort(rng.uniform(0, 20, 1800))
    t[0], t[-1] = 0.0, 20.0
    phi = speed * t / radius
    xy = radius * np.stack([np.sin(phi), 1 - np.cos(phi)], axis=1)
    xy += rng.normal(0, 0.003, xy.shape)
    at = step_times(t, xy, CFG.step_length)
    assert len(at) - 1 == pytest.approx(speed * 20 / CFG.step_length, rel=0.02)
    ts = track_steps(t, xy, CFG)
    mid = 0.5 * (ts.t[1:] + ts.t[:-1])
    err = np.rad2deg(wrap_angle(ts.heading - speed * mid / radius))
    assert np.sqrt(np.mean(err[5:-5] ** 2)) < 1.7


# in the slow tier; covered in the fast tier by the dense-trial encoder: test_encode_cli_smooth
# and the 90 Hz step-fitting tests of this file
@pytest.mark.slow
def test_encode_fits_dense_trials_and_recovers_eta(study, qtables, tmp_path):
    """The MLE's η from a 90 Hz recording is that of the exact walk (it was 0.55 of it)."""
    import bayes_modirl as bm

    write_study(study, tmp_path)
    exact, rep = encode_files(tmp_path / "trajectories.csv", tmp_path / "layout.csv")
    assert rep.fitted == {}  # one sample per step: resampled by arc length
    tracker_recording(study, Tracker(rate_hz=90), seed=3).to_csv(
        tmp_path / "tracked.csv", index=False
    )
    steps, rep = encode_files(tmp_path / "tracked.csv", tmp_path / "layout.csv")
    assert len(rep.fitted) == 2 and "gait sway" in str(rep)
    assert len(steps) == len(exact) - 2  # the first step of each trial has no heading
    same = exact.groupby("trial").apply(lambda g: g.iloc[1:]).reset_index(drop=True)
    for c, share in (
        ("action", 0.99),
        ("s_target", 0.97),
        ("s_obstacle", 0.97),
        ("s_walkway", 0.9),
    ):
        # (this walker's headings often lie within 0.2° of a walkway-direction bin edge)
        assert np.mean(steps[c].to_numpy() == same[c].to_numpy()) > share, c
    eta = [bm.fit(s, method="mle", qtables=qtables).fits[0].summary["eta"]["mean"]
           for s in (exact, steps)]  # fmt: skip
    assert eta[1] == pytest.approx(eta[0], rel=0.15)
    plain, rep = encode_files(tmp_path / "tracked.csv", tmp_path / "layout.csv", smooth=0)
    assert rep.fitted == {}
    eta_plain = bm.fit(plain, method="mle", qtables=qtables).fits[0].summary["eta"]["mean"]
    assert eta_plain < 0.8 * eta[0]  # what arc-length resampling gave


def test_smooth_needs_times(tmp_path):
    (tmp_path / "t.csv").write_text(
        "subject,trial,x,y\n" + "".join(f"S1,1,{0.05 * i:.2f},0\n" for i in range(40))
    )
    (tmp_path / "l.csv").write_text("trial,kind,x,y,width\n1,path,0,0,1\n1,path,5,0,1\n")
    with pytest.raises(InputError, match=r"t\.csv: subject S1, trial 1: smooth = 0\.1 s needs"):
        encode_files(tmp_path / "t.csv", tmp_path / "l.csv", smooth=0.1)
    steps, _ = encode_files(tmp_path / "t.csv", tmp_path / "l.csv")  # no times: arc length
    assert len(steps) == 13


def test_encode_cli_smooth(study, tmp_path, capsys):
    write_study(study, tmp_path)
    rec = tracker_recording(study, Tracker(rate_hz=90), seed=0)
    rec.to_csv(tmp_path / "tracked.csv", index=False)
    args = ["encode", str(tmp_path / "tracked.csv"), str(tmp_path / "layout.csv"), "--out"]
    assert main([*args, str(tmp_path / "a.csv"), "--smooth", "0.2"]) == 0
    assert "dense trials had their steps fitted" in capsys.readouterr().err
    assert main([*args, str(tmp_path / "b.csv"), "--smooth", "0"]) == 0
    assert "fitted" not in capsys.readouterr().err
    a, b = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    assert len(a) == 2 * 299 and len(a) != len(b)
    assert main([*args, str(tmp_path / "c.csv"), "--smooth", "-1"]) == 2
    assert "--smooth: must be 0 or a positive number, got '-1'" in capsys.readouterr().err
    assert not (tmp_path / "c.csv").exists()
