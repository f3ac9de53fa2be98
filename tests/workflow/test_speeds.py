"""A world with speeds in its action set, end to end: the simulator's walks encode back to
its own steps (one per ``step_seconds``), and a fit recovers the weights it walked with."""

import warnings

import numpy as np
import pytest

import bayes_modirl as bm
from bayes_modirl.errors import InputError
from bayes_modirl.workflow.io import read_layout, read_trajectories, state_columns
from bayes_modirl.workflow.simulate import write_study
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.qtables import load_qtables

TRUE_W, TRUE_ETA = np.array([0.5, 0.3, 0.2]), 20.0
COLS = ["action", *state_columns()]


@pytest.fixture(scope="module")
def walked(tmp_path_factory):
    cfg = WorldConfig(speeds=[0, 0.7, 1.4], step_seconds=0.4, step_length=0.4)
    q = load_qtables(cfg)
    study = bm.simulate_study(TRUE_W, TRUE_ETA, n_trials=4, n_steps=150, seed=1, qtables=q)
    folder = tmp_path_factory.mktemp("speeds")
    write_study(study, folder)
    return cfg, q, study, folder


def test_the_walks_encode_back_to_their_own_steps(walked):
    cfg, _, study, folder = walked
    traj = read_trajectories(folder / "trajectories.csv")
    assert np.allclose(np.diff(traj["t"].to_numpy()[:5]), 0.4)  # one sample per step
    steps, report = bm.encode_study(traj, read_layout(folder / "layout.csv"), cfg)
    assert report.n_trials == 4 and len(steps) == len(study.steps)
    np.testing.assert_array_equal(steps[COLS].to_numpy(), study.steps[COLS].to_numpy())
    # every kind of action is walked: stops and both speeds
    counts = np.bincount(study.steps["action"], minlength=cfg.n_actions)
    assert counts[cfg.action_labels.index("stop")] > 0
    assert counts[1:6].sum() > 0 and counts[6:].sum() > 0
    # without headings the first step of each trial only fixes the heading
    layout = read_layout(folder / "layout.csv")
    steps, _ = bm.encode_study(traj.drop(columns=["heading"]), layout, cfg)
    assert len(steps) == len(study.steps) - 4


def test_the_samples_need_times(walked):
    cfg, _, _, folder = walked
    traj = read_trajectories(folder / "trajectories.csv").drop(columns=["t"])
    with pytest.raises(InputError, match=r"subject S01, trial 1: the world has speeds"):
        bm.encode_study(traj, read_layout(folder / "layout.csv"), cfg)


def test_a_fit_recovers_the_weights_and_eta(walked):
    _, q, study, _ = walked
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = bm.fit(study.steps, qtables=q, seed=0)
    s = fit.summary()
    z = (s["mean"].to_numpy() - TRUE_W) / s["sd"].to_numpy()
    assert np.all(np.abs(z) < 3), z
    eta_z = (s["eta_mean"].iloc[0] - TRUE_ETA) / s["eta_sd"].iloc[0]
    assert abs(eta_z) < 3, eta_z
    assert s["r_hat_max"].max() <= 1.01


def test_check_names_encode_and_fit_and_the_actions_by_speed(walked, tmp_path):
    cfg, _, _, folder = walked
    report = bm.check_recording(
        folder / "trajectories.csv", folder / "layout.csv", tmp_path / "check", config=cfg
    )
    j = report.to_json()
    assert j["route"]["route"] == "encode + fit" and "speeds" in j["route"]["why"]
    assert j["actions"] == list(cfg.action_labels) and len(j["action_share"]) == cfg.n_actions
    assert "stop " in str(report) and (tmp_path / "check" / "turns.png").is_file()
