"""Sampler trouble and unidentified weights reach the user of `fit`: the ``--json``
diagnostics (single-subject and hierarchical fits), ``summary.csv`` and Python warnings."""

import json

import pandas as pd
import pytest

from bayes_modirl.inference import IdentifiabilityWarning, SamplerWarning
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit
from bayes_modirl.workflow.simulate import simulate_study, write_study


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study(
        [[0.5, 0.3, 0.2], [0.3, 0.3, 0.4]],
        20.0,
        n_subjects=2,
        n_trials=1,
        n_steps=40,
        seed=51,
        qtables=qtables,
    )


def test_cli_json_and_summary_report_too_short_chains(study, tmp_path, capsys):
    write_study(study, tmp_path)
    argv = ["fit", str(tmp_path / "steps.csv"), "--draws", "20", "--warmup", "20"]
    argv += ["--chains", "2", "--json", "--out", str(tmp_path / "fit")]
    with pytest.warns(SamplerWarning, match="sampler trouble"):
        assert main(argv) == 0
    captured = capsys.readouterr()
    (entry,) = json.loads(captured.out)["fits"]
    diagnostics = entry["diagnostics"]
    assert diagnostics["ess_tail_min"] < 200 and diagnostics["ess_bulk_min"] < 200
    assert any(w.startswith("bulk ESS") and "--draws" in w for w in diagnostics["warnings"])
    summary = pd.read_csv(tmp_path / "fit" / "summary.csv")
    assert summary["warnings"].str.contains("bulk ESS").all()
    assert {"ess_tail_min", "warnings"} <= set(summary.columns)


# in the slow tier; covered in the fast tier by per-subject sampler warnings of a hierarchical
# fit: tests/workflow/test_hierarchical.py::test_sampler_trouble_is_one_warning_per_fit
@pytest.mark.slow
def test_hierarchical_json_reports_trouble(study, qtables):
    with pytest.warns(SamplerWarning, match="sampler trouble"):
        res = fit(
            study.steps,
            hierarchical=True,
            eta=20.0,
            draws=20,
            warmup=20,
            chains=1,
            seed=0,
            qtables=qtables,
        )
    out = res.to_json()
    assert [f["subject"] for f in out["fits"]] == ["S01", "S02", "population"]
    for entry in out["fits"]:
        assert entry["diagnostics"]["warnings"], entry["subject"]
        assert entry["diagnostics"]["ess_tail_min"] is not None


def test_unidentified_weights_reach_the_json(study, tmp_path, capsys):
    steps = study.steps.assign(action=2)  # a demonstrator who always walks straight on
    steps.to_csv(tmp_path / "steps.csv", index=False)
    with pytest.warns(IdentifiabilityWarning):
        code = main(
            ["fit", str(tmp_path / "steps.csv"), "--method", "mle", "--eta", "20", "--json"]
        )
    assert code == 0
    (entry,) = json.loads(capsys.readouterr().out)["fits"]
    assert entry["diagnostics"]["warnings"][0].startswith("all 80 observed actions are action 2")
