"""``--gamma`` on the command line: parsing, simulated walkers' γ, fixed-γ methods refusing, the
MLE's γ in the JSON."""

from __future__ import annotations

import json

import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import parse_gamma
from bayes_modirl.workflow.io import steps_world

MODULES = ("target", "obstacle", "walkway")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (None, None),
        ("free", "free"),
        ("0.9", (0.9, 0.9, 0.9)),
        ("0.9,0.8,0.95", (0.9, 0.8, 0.95)),
        ("walkway=0.8", (None, None, 0.8)),
        ({"target": 0.6}, (0.6, None, None)),
    ],
)
def test_parse_gamma(text, expected):
    assert parse_gamma(text, MODULES) == expected


@pytest.mark.parametrize("text", ["0.9,0.8", "1.0", "path=0.8", "x"])
def test_parse_gamma_refuses_bad_values(text):
    with pytest.raises(InputError):
        parse_gamma(text, MODULES)


def test_simulate_records_the_gamma_and_gridwalk_refuses_a_free_one(tmp_path, capsys):
    sim = ["simulate", "--weights", "0.5,0.3,0.2", "--trials", "2", "--steps", "20"]
    assert main([*sim, "--gamma", "0.6,0.95,0.8", "--out", str(tmp_path)]) == 0
    assert steps_world(tmp_path / "steps.csv").gamma == (0.6, 0.95, 0.8)
    steps = str(tmp_path / "steps.csv")
    code = main(["fit", steps, "--method", "gridwalk", "--eta", "30", "--gamma", "free"])
    assert code != 0
    assert "fixed-gamma method" in capsys.readouterr().err


def test_fit_mle_with_free_gamma_prints_gamma_in_the_json(tmp_path, capsys):
    sim = ["simulate", "--weights", "0.5,0.3,0.2", "--trials", "2", "--steps", "150"]
    assert main([*sim, "--gamma", "0.6,0.95,0.8", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    steps = str(tmp_path / "steps.csv")
    argv = ["fit", steps, "--method", "mle", "--eta", "30", "--gamma", "free", "--json"]
    assert main(argv) == 0
    (fit,) = json.loads(capsys.readouterr().out)["fits"]
    gamma = fit["gamma"]
    assert set(gamma) == {"mean", "sd", "hdi_low", "hdi_high"}
    assert all(0.5 <= g <= 0.99 for g in gamma["mean"])
    pairs = zip(gamma["hdi_low"], gamma["mean"], strict=True)
    assert all(lo is None or 0.5 <= lo <= m for lo, m in pairs)
