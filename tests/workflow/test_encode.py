"""Encoding raw trajectories: the simulator's own walks reproduce its steps; robustness."""

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.encode import encode_files, encode_study
from bayes_modirl.workflow.io import read_layout, read_steps, read_trajectories, state_columns
from bayes_modirl.workflow.simulate import simulate_study, write_study

COLS = ["action", *state_columns()]


@pytest.fixture(scope="module")
def sim(tmp_path_factory, qtables):
    folder = tmp_path_factory.mktemp("sim")
    st = simulate_study(
        [[0.5, 0.3, 0.2], [0.7, 0.1, 0.2]],
        30.0,
        n_subjects=2,
        n_trials=2,
        n_steps=200,
        seed=4,
        qtables=qtables,
    )
    write_study(st, folder)
    return st, folder


def test_encoding_the_simulators_files_reproduces_its_steps(sim):
    st, folder = sim
    steps, report = encode_files(folder / "trajectories.csv", folder / "layout.csv")
    assert report.n_trials == 4 and report.n_dropped == 0
    assert len(steps) == len(st.steps)
    agree = (steps[COLS].to_numpy() == st.steps[COLS].to_numpy()).mean()
    assert agree > 0.995


def test_noise_jitter_missing_samples(sim):
    st, folder = sim
    rng = np.random.default_rng(0)
    traj = read_trajectories(folder / "trajectories.csv")
    lay = read_layout(folder / "layout.csv")
    noisy = traj.copy()
    noisy["x"] += rng.normal(0, 0.001, len(noisy))
    noisy["y"] += rng.normal(0, 0.001, len(noisy))
    noisy["t"] += rng.uniform(-0.01, 0.01, len(noisy))  # timing jitter (order kept)
    missing = rng.choice(np.arange(1, len(noisy)), 25, replace=False)
    noisy.loc[missing, "y"] = np.nan
    noisy = noisy.sample(frac=1.0, random_state=1)  # rows shuffled: ordered by t
    steps, report = encode_study(noisy, lay)
    assert report.n_dropped == 25
    # noise lengthens the path a little and shifts the resampled points, so steps no longer
    # align one to one; the behaviour they describe stays the same
    assert abs(len(steps) - len(st.steps)) < 0.03 * len(st.steps)
    marginals = {
        "action": lambda d: d["action"],
        "walkway distance": lambda d: d["s_walkway"] // 11,
        "walkway direction": lambda d: d["s_walkway"] % 11,
        "target distance": lambda d: d["s_target"] // 11,
        "obstacle bearing": lambda d: d["s_obstacle"] % 11,
    }
    for name, f in marginals.items():
        p = np.bincount(f(steps), minlength=11) / len(steps)
        q = np.bincount(f(st.steps), minlength=11) / len(st.steps)
        assert 0.5 * np.abs(p - q).sum() < 0.1, name


def test_without_heading_and_irregular_sampling(sim):
    st, folder = sim
    traj = read_trajectories(folder / "trajectories.csv").drop(columns=["heading"])
    # keep every second sample (irregular: plus a few extra gaps)
    keep = np.ones(len(traj), bool)
    keep[1::2] = False
    keep[np.arange(0, len(traj), 37)] = True
    steps, _ = encode_study(traj[keep].reset_index(drop=True), read_layout(folder / "layout.csv"))
    # one step fewer per trial: the first point only fixes the heading
    assert len(steps) <= len(st.steps) - 4
    assert len(steps) > 0.9 * len(st.steps)


def test_layout_per_trial_only_and_trials_without_targets(qtables, tmp_path):
    traj = pd.DataFrame({"subject": "A", "trial": "1", "x": np.arange(30) * 0.133, "y": 0.0})
    lay = pd.DataFrame(
        {
            "trial": ["1", "1", "1"],
            "kind": ["path", "path", "obstacle"],
            "x": [0.0, 20.0, 2.0],
            "y": [0.0, 0.0, 1.0],
            "width": [1.5, 1.5, np.nan],
        }
    )
    steps, _ = encode_study(traj, lay)
    assert len(steps) == 28
    assert (steps["s_target"] == 10 * 11 + 5).all()  # no target: distance ∞, bearing 0
    assert (steps["action"] == 2).all()  # straight ahead


def test_errors_name_file_and_trial(sim, tmp_path):
    _, folder = sim
    lay = pd.read_csv(folder / "layout.csv")
    lay[lay["trial"] != 2].to_csv(tmp_path / "layout.csv", index=False)
    with pytest.raises(InputError, match=r"layout.csv: no layout for subject S01, trial 2"):
        encode_files(folder / "trajectories.csv", tmp_path / "layout.csv")
    traj = pd.read_csv(folder / "trajectories.csv")
    traj.head(2).to_csv(tmp_path / "t.csv", index=False)
    with pytest.raises(InputError, match=r"t.csv: subject S01, trial 1 has 2 usable samples"):
        encode_files(tmp_path / "t.csv", folder / "layout.csv")
    traj = traj.astype({"x": object})
    traj.loc[5, "x"] = "abc"
    traj.to_csv(tmp_path / "t.csv", index=False)
    with pytest.raises(InputError, match=r"t.csv, line 7, column 'x': expected a number"):
        encode_files(tmp_path / "t.csv", folder / "layout.csv")


def test_encode_cli(sim, tmp_path, capsys):
    st, folder = sim
    out = tmp_path / "steps.csv"
    assert (
        main(
            [
                "encode",
                str(folder / "trajectories.csv"),
                str(folder / "layout.csv"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "encoded 4 trials" in capsys.readouterr().err
    assert len(read_steps(out)) == len(st.steps)


def test_subjects_with_different_numbers_of_trials_and_layout_per_subject(qtables):
    a = simulate_study(
        [0.5, 0.3, 0.2], 30.0, n_subjects=1, n_trials=3, n_steps=80, seed=1, qtables=qtables
    )
    b = simulate_study(
        [0.2, 0.3, 0.5], 30.0, n_subjects=1, n_trials=1, n_steps=80, seed=2, qtables=qtables
    )
    traj = pd.concat([a.trajectories, b.trajectories.assign(subject="S02")])
    lay = pd.concat([a.layout, b.layout.assign(subject="S02")])
    steps, report = encode_study(traj.astype({"trial": str}), lay.astype({"trial": str}))
    assert report.n_trials == 4
    assert steps.groupby("subject")["trial"].nunique().to_dict() == {"S01": 3, "S02": 1}
    cols = ["action", *state_columns()]
    ref = pd.concat([a.steps, b.steps.assign(subject="S02")])[cols].to_numpy()
    assert (steps[cols].to_numpy() == ref).mean() > 0.995
