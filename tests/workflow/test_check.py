"""`bayes-modirl check`: a report on a recording before fitting, and tracker-like recordings."""

import json

import numpy as np
import pytest

import bayes_modirl as bm
from bayes_modirl.workflow.check import check_recording
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.simulate import simulate_study, tracker_recording, write_study
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.tracker import Tracker, record

PLOTS = ("sampling.png", "turns.png", "walkway.png", "objects.png")


def test_check_on_the_bundled_example(tmp_path, capsys):
    ex = bm.EXAMPLE_DIR
    code = main(["check", str(ex / "trajectories.csv"), str(ex / "layout.csv"), "--out",
                 str(tmp_path / "c")])  # fmt: skip
    assert code == 0
    for name in (*PLOTS, "summary.txt", "check.json", "trials.csv"):
        assert (tmp_path / "c" / name).stat().st_size > 0, name
    j = json.loads((tmp_path / "c" / "check.json").read_text())
    assert j["trials"] == 48 and j["gaps"] == 0 and j["missing_positions"] == 0
    assert j["median_rate_hz"] == pytest.approx(10.0)  # one sample per 0.1 s step
    assert j["median_sample_spacing_m"] == pytest.approx(0.133, rel=1e-3)
    assert j["share_between_actions"] < 0.01  # exact walks: every turn is an action
    assert np.isclose(sum(j["action_share"]), 1.0)
    assert j["suggestion"] == {}
    # one sample per step with the headings: the simulator's own steps, encoded
    assert j["route"]["route"] == "encode + fit"
    assert "the samples are its steps" in j["route"]["why"]
    assert "agree" in capsys.readouterr().out


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=5, qtables=qtables)


def test_tracker_recording_has_the_rate_sway_and_losses_asked_for(study):
    xy = study.episodes.xy[0]
    rng = np.random.default_rng(0)
    t, _ = record(xy, 0.1, Tracker(rate_hz=90, noise_m=0.0, lost=0.05), rng)
    assert np.all(np.diff(t) > 0)
    assert abs(len(t) / (30 * 90 + 1) - 0.95) < 0.02  # 5 % lost
    assert np.median(np.diff(t)) == pytest.approx(1 / 90, rel=0.05)
    # without noise the recording is the body path plus the sway: lateral, ±2.5 cm
    _, swayed = record(xy, 0.1, Tracker(rate_hz=90, noise_m=0, lost=0, jitter=0), rng)
    _, exact = record(xy, 0.1, Tracker(rate_hz=90, sway_m=0, noise_m=0, lost=0, jitter=0), rng)
    offset = np.hypot(*(swayed - exact).T)
    assert offset.max() == pytest.approx(0.025, rel=0.02)
    assert np.sqrt(np.mean(offset**2)) == pytest.approx(0.025 / np.sqrt(2), rel=0.1)
    assert np.allclose(exact[0], xy[0]) and np.allclose(exact[-1], xy[-1])


@pytest.mark.parametrize("rate", [90.0, 3.3])
def test_check_on_a_degraded_recording(study, tmp_path, rate):
    write_study(study, tmp_path)
    traj = tracker_recording(study, Tracker(rate_hz=rate), seed=1)
    assert "heading" not in traj.columns
    traj.to_csv(tmp_path / "trajectories.csv", index=False)
    rep = check_recording(tmp_path / "trajectories.csv", tmp_path / "layout.csv", tmp_path / "c")
    for name in PLOTS:
        assert (tmp_path / "c" / name).exists()
    j = rep.to_json()
    assert j["median_rate_hz"] == pytest.approx(rate, rel=0.05)
    assert j["median_speed_m_s"] == pytest.approx(1.33, rel=0.1)
    route = j["route"]
    if rate < 10:  # samples 0.4 m apart: one model step per sample is suggested
        assert j["share_between_actions"] > 0.2  # what misassigned actions look like
        assert j["suggestion"]["step_length"] == pytest.approx(1.33 / rate, rel=0.1)
        assert j["fitted_trials"] == 0 and j["sway_rms_m"] is None
        # the route is fit-sparse, with the command; the step length its second option
        assert route["route"] == "fit-sparse"
        assert route["commands"] == [
            f"bayes-modirl fit-sparse {tmp_path / 'trajectories.csv'} "
            f"{tmp_path / 'layout.csv'} --out fit/"
        ]
        step = j["suggestion"]["step_length"]
        assert f"step_length = {step}" in route["alternative"]
        text = str(rep)
        assert "route: fit-sparse" in text and "bayes-modirl fit-sparse" in text
        assert "suggested world: step_length" not in text and "or: encode" in text
    else:
        assert route["route"] == "encode + fit" and route["alternative"] is None
        assert route["commands"][0].startswith("bayes-modirl encode ")
        assert "route: encode + fit" in str(rep)
        # the steps fitted to the samples, the sway (2.5 cm at 0.9 Hz) taken out
        assert j["share_between_actions"] < 0.06  # 0.46 when resampled by arc length
        assert j["fitted_trials"] == 2 and "gait sway" in str(rep)
        assert j["sway_rms_m"] == pytest.approx(0.025 / np.sqrt(2), rel=0.15)
        assert j["sway_hz"] == pytest.approx(0.9, abs=0.03)
        assert j["suggestion"] == {}


def test_suggested_step_length_is_the_walkers(tmp_path):
    """Walks with 0.25 m steps, checked against the default world's 0.133 m."""
    cfg = WorldConfig(step_length=0.25, mc_samples=200)
    st = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=150, seed=2, config=cfg)
    write_study(st, tmp_path)
    rep = check_recording(tmp_path / "trajectories.csv", tmp_path / "layout.csv")
    assert rep.suggestion["step_length"] == pytest.approx(0.25, rel=0.1)
    assert "samples are" in rep.suggestion["why"]
    # at the suggested step length the turns are the actions again
    assert rep.between < 0.05 and "turns_deg" not in rep.suggestion


def test_suggested_turns_when_the_walker_turns_less(tmp_path):
    cfg = WorldConfig(turns_deg=(-8, -4, 0, 4, 8), mc_samples=200)
    st = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=150, seed=2, config=cfg)
    write_study(st, tmp_path)
    rep = check_recording(tmp_path / "trajectories.csv", tmp_path / "layout.csv")
    assert max(rep.suggestion["turns_deg"]) <= 10 and len(rep.suggestion["turns_deg"]) == 5


def test_check_bad_input_is_one_error(tmp_path, capsys):
    (tmp_path / "t.csv").write_text("subject,trial,x\nS1,1,0\n")
    (tmp_path / "l.csv").write_text("trial,kind,x,y\n1,path,0,0\n")
    code = main(["check", str(tmp_path / "t.csv"), str(tmp_path / "l.csv"), "--out",
                 str(tmp_path / "c")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "missing column 'y'" in err and not (tmp_path / "c").exists()
