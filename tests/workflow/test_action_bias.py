"""`fit --action-bias` and `fit(..., action_bias=True)`: the JSON, ``summary.csv``, the
DataTree, a reloaded fit, hierarchical subject and population biases, and refusals."""

import json

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit, load_fit
from bayes_modirl.workflow.simulate import simulate_study, write_study

BIAS_KEYS = {"mean", "sd", "hdi_low", "hdi_high"}


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study(
        [[0.5, 0.3, 0.2], [0.2, 0.2, 0.6]],
        30.0,
        n_subjects=2,
        n_trials=2,
        n_steps=150,
        seed=71,
        qtables=qtables,
    )


def test_cli_action_bias_by_subject(study, tmp_path, capsys):
    write_study(study, tmp_path)
    argv = ["fit", str(tmp_path / "steps.csv"), "--method", "mle", "--by-subject"]
    assert main([*argv, "--action-bias", "--json", "--out", str(tmp_path / "fit")]) == 0
    fits = json.loads(capsys.readouterr().out)["fits"]
    for entry in fits:
        bias = entry["action_bias"]
        assert set(bias) == BIAS_KEYS and all(len(v) == 5 for v in bias.values())
        assert abs(sum(bias["mean"])) < 1e-9  # zero-sum
        low, mean, high = (np.array(bias[k]) for k in ("hdi_low", "mean", "hdi_high"))
        assert np.all((low < mean) & (mean < high))
    summary = pd.read_csv(tmp_path / "fit" / "summary.csv")
    columns = [f"action_bias_{a}" for a in range(5)]
    assert set(columns) <= set(summary.columns)
    first = summary[summary["subject"] == fits[0]["subject"]]
    np.testing.assert_allclose(first[columns].to_numpy()[0], fits[0]["action_bias"]["mean"])
    reloaded = load_fit(tmp_path / "fit").to_json()["fits"]
    assert [f["action_bias"] for f in reloaded] == [f["action_bias"] for f in fits]
    tree = load_fit(tmp_path / "fit").fits[0].datatree
    assert tree["point_estimate"].dataset["action_bias"].dims == ("action",)


@pytest.mark.parametrize("method", ["gridwalk", "paper-ml", "paper-rml"])
def test_cli_refuses_action_bias_for_estimators_without_it(study, tmp_path, capsys, method):
    write_study(study, tmp_path)
    argv = ["fit", str(tmp_path / "steps.csv"), "--method", method, "--eta", "30"]
    assert main([*argv, "--action-bias"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"nuts, mle, vi, not with {method}" in err


# in the slow tier; covered in the fast tier by the hierarchical fits of
# tests/workflow/test_hierarchical.py and tests/test_contrasts.py (free eta: the bias is on)
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::bayes_modirl.inference.SamplerWarning")
def test_hierarchical_action_bias(study, qtables):
    res = fit(
        study.steps,
        hierarchical=True,
        action_bias=True,
        draws=60,
        warmup=60,
        chains=1,
        seed=0,
        qtables=qtables,
    )
    post = res.datatree["posterior"].dataset
    assert post["action_bias"].dims == ("chain", "draw", "subject", "action")
    assert post["pop_action_bias"].dims == ("chain", "draw", "group", "action")
    np.testing.assert_allclose(post["action_bias"].sum("action"), 0.0, atol=1e-4)
    out = res.to_json()["fits"]
    assert [f["subject"] for f in out] == ["S01", "S02", "population"]
    for entry in out:
        assert set(entry["action_bias"]) == BIAS_KEYS and len(entry["action_bias"]["mean"]) == 5
    assert res.datatree.attrs["action_bias"] == 1


@pytest.fixture(scope="module")
def biased_walker(qtables):
    """The simulated walker with straight ahead favoured by +1.5 nats (zero-sum: +1.2 on
    straight, −0.3 on each turn)."""
    bias = np.zeros(5)
    bias[2] = 1.5
    st = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=4, n_steps=300, seed=3,
                        qtables=qtables, action_bias=bias)  # fmt: skip
    return st, bias - bias.mean()


# in the slow tier; recovery with and without the bias is covered in the fast tier by
# tests/inference/test_action_bias.py::test_nuts_recovers_weights_and_bias_and_is_biased_without_it
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::bayes_modirl.inference.diagnostics.SamplerWarning")
def test_simulated_walker_with_a_bias_is_recovered_with_it(biased_walker, qtables):
    st, truth = biased_walker
    with_bias = fit(st.steps, qtables=qtables, action_bias=True, seed=1, draws=400, warmup=400,
                    chains=2).fits[0].summary  # fmt: skip
    w, b = with_bias["weights"], with_bias["action_bias"]
    for n, true_w in enumerate((0.5, 0.3, 0.2)):
        assert w["hdi_low"][n] <= true_w <= w["hdi_high"][n], w
    for a in range(5):
        assert b["hdi_low"][a] <= truth[a] <= b["hdi_high"][a], b
    without = fit(st.steps, qtables=qtables, action_bias=False, seed=1, draws=400, warmup=400,
                  chains=2).fits[0].summary  # fmt: skip
    default = fit(st.steps, qtables=qtables, seed=1, draws=400, warmup=400,
                  chains=2).fits[0].summary  # fmt: skip
    assert default["action_bias"] == b  # η free: on by default
    # in this world the bias hardly moves the weights (no module's values single out going
    # straight), but a model without it explains the walker much worse, step by step
    gain = (
        with_bias["fit_quality"]["log_score_per_step"]
        - without["fit_quality"]["log_score_per_step"]
    )
    assert gain > 0.1, (with_bias["fit_quality"], without["fit_quality"])
