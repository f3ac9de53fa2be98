"""The command line: simulate, qtables, plot; bad arguments give one line and exit 2."""

import json
import subprocess
import sys

import pandas as pd
import pytest

from bayes_modirl.workflow.cli import main

SIM = [
    "simulate",
    "--weights",
    "0.5,0.3,0.2",
    "--eta",
    "30",
    "--trials",
    "2",
    "--steps",
    "60",
    "--subjects",
    "2",
    "--seed",
    "0",
]


def test_simulate_writes_the_study(tmp_path, capsys):
    assert main([*SIM, "--out", str(tmp_path)]) == 0
    for f in ("trajectories.csv", "layout.csv", "steps.csv", "truth.json"):
        assert (tmp_path / f).stat().st_size > 0
    steps = pd.read_csv(tmp_path / "steps.csv")
    assert list(steps.columns) == [
        "subject",
        "trial",
        "step",
        "action",
        "s_target",
        "s_obstacle",
        "s_walkway",
    ]
    assert len(steps) == 2 * 2 * 60
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["weights"]["S01"] == {"target": 0.5, "obstacle": 0.3, "walkway": 0.2}
    assert truth["eta"]["S02"] == 30 and truth["seed"] == 0 and "world" in truth
    layout = pd.read_csv(tmp_path / "layout.csv")
    assert layout.loc[layout["kind"] == "path", "width"].notna().all()


def test_same_seed_identical_files_other_seed_differs(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert main([*SIM, "--out", str(a)]) == 0
    assert main([*SIM, "--out", str(b)]) == 0
    assert main([*SIM[:-1], "1", "--out", str(c)]) == 0
    for f in ("trajectories.csv", "layout.csv", "steps.csv", "truth.json"):
        assert (a / f).read_bytes() == (b / f).read_bytes()
    assert (a / "steps.csv").read_bytes() != (c / "steps.csv").read_bytes()


def test_named_weights_equal_positional(tmp_path):
    named = [*SIM]
    named[2] = "walkway=0.2,target=0.5,obstacle=0.3"
    assert main([*SIM, "--out", str(tmp_path / "a")]) == 0
    assert main([*named, "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a/steps.csv").read_bytes() == (tmp_path / "b/steps.csv").read_bytes()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--weights", "0.5,0.5"], "expected 3 values"),
        (["--weights", "0.5,-0.3,0.8"], "non-negative"),
        (["--weights", "0.5,0.3,0.3"], "sum to 1"),
        (["--weights", "target=0.5,obstacle=0.3,path=0.2"], "unknown module 'path'"),
        (["--weights", "0.5,0.3,abc"], "not a number"),
        (["--weights", "0.5,0.3,0.2", "--steps", "0"], "--steps: must be at least 1"),
        (["--weights", "0.5,0.3,0.2", "--steps", "-5"], "--steps: must be at least 1"),
        (["--weights", "0.5,0.3,0.2", "--eta", "-1"], "--eta: must be a positive number"),
    ],
)
def test_bad_simulate_arguments_one_line(tmp_path, capsys, args, message):
    code = main(["simulate", *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_console_script_error_has_no_traceback(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "bayes_modirl",
            "simulate",
            "--weights",
            "1,1,1",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["bayes-modirl: error: weights: must sum to 1, got 3"]


def test_qtables_export(tmp_path):
    assert main(["qtables", "--out", str(tmp_path / "q.csv")]) == 0
    df = pd.read_csv(tmp_path / "q.csv")
    assert len(df) == 1815 and set(df["module"]) == {"target", "obstacle", "walkway"}


def test_plots_are_pngs(tmp_path):
    assert main(["plot", "values", "--out", str(tmp_path / "v.png")]) == 0
    assert main([*SIM, "--out", str(tmp_path / "sim")]) == 0
    assert (
        main(
            [
                "plot",
                "trajectories",
                str(tmp_path / "sim"),
                "--subject",
                "S02",
                "--out",
                str(tmp_path / "t.png"),
            ]
        )
        == 0
    )
    for f in ("v.png", "t.png"):
        assert (tmp_path / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (
        main(
            [
                "plot",
                "trajectories",
                str(tmp_path / "sim"),
                "--subject",
                "S09",
                "--out",
                str(tmp_path / "x.png"),
            ]
        )
        == 2
    )
