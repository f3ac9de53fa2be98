"""Simulated walkers with known weights in the recorded ETH crowd, the others replayed:
their files encode back to the simulator's own steps, and a fit recovers the weights."""

import numpy as np
import pandas as pd
import pytest

import bayes_modirl as bm
from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.simulate import simulate_in_crowd, write_study
from bayes_modirl.world.qtables import load_qtables
from bayes_modirl.world.worldfile import read_world

TRUTH = {"goal": 0.5, "wall": 0.2, "pedestrian": 0.3}


@pytest.fixture(scope="module")
def crowd(tmp_path_factory):
    folder = tmp_path_factory.mktemp("eth")
    bm.import_ewap(bm.ETH_DIR, folder)
    return folder


@pytest.fixture(scope="module")
def walkers(crowd, tmp_path_factory):
    q = load_qtables(read_world(crowd / "world.toml"))
    study = simulate_in_crowd(crowd, list(TRUTH.values()), 30.0, walkers=30, seed=3, qtables=q)
    out = tmp_path_factory.mktemp("sim")
    write_study(study, out)
    return study, out, q


def test_each_walker_replaces_a_pedestrian_in_the_recorded_scene(crowd, walkers):
    study, out, q = walkers
    recorded = pd.read_csv(crowd / "trajectories.csv")
    names = study.steps["subject"].unique()
    assert len(names) == 30 and len(study.steps) == 30 * 20
    for name in names[:5]:
        mine = study.trajectories[study.trajectories["subject"] == name]
        theirs = recorded[recorded["subject"] == name]
        # where and when the pedestrian was first seen, one step per recorded interval
        np.testing.assert_allclose(mine[["x", "y"]].iloc[0], theirs[["x", "y"]].iloc[0])
        np.testing.assert_allclose(np.diff(mine["t"]), 0.4, atol=1e-6)
        assert mine["t"].iloc[0] == pytest.approx(theirs["t"].iloc[0])
    # the walkers' files encode back to the simulator's steps: the replayed crowd is seen
    # where it was recorded at each step's time, the walker's own track never
    steps, _ = bm.encode_files(out / "trajectories.csv", out / "layout.csv", q.config)
    cols = ["action", "s_goal", "s_wall", "s_pedestrian"]
    np.testing.assert_array_equal(steps[cols].to_numpy(), study.steps[cols].to_numpy())
    # others are met: the pedestrian module leaves its farthest bin on many steps
    far = bm.ObjectModule("p", objects="pedestrian").n_states(q.config) - 1
    assert (study.steps["s_pedestrian"] < far - 11).mean() > 0.3


def test_their_weights_are_recovered(walkers):
    """30 walkers of 20 steps, pooled: every weight within 3 posterior sd of the truth."""
    study, _, q = walkers
    s = bm.fit(study.steps, qtables=q, seed=0).fits[0].summary
    mean, sd = np.array(s["weights"]["mean"]), np.array(s["weights"]["sd"])
    assert s["diagnostics"]["r_hat_max"] < 1.01 and s["diagnostics"]["divergences"] == 0
    assert np.all(np.abs(mean - list(TRUTH.values())) < 3 * sd), (mean, sd)
    assert np.all(sd < 0.2)  # (the data say something about each)


def test_the_command_line_and_its_errors(crowd, tmp_path):
    out = tmp_path / "sim"
    args = ["simulate", "--crowd", str(crowd), "--subjects", "2", "--steps", "5"]
    assert main([*args, "--weights", "goal=0.5,wall=0.2,pedestrian=0.3", "--out", str(out)]) == 0
    assert len(pd.read_csv(out / "steps.csv")) == 10
    with pytest.raises(InputError, match="190 intervals or more; 2 walkers"):
        simulate_in_crowd(crowd, list(TRUTH.values()), walkers=2, n_steps=190)
    assert main([*args, "--weights", "0.5,0.2,0.3", "--world", "w.toml", "--out", "x"]) == 2
