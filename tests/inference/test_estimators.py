"""The estimator table: what each method supports, checked in one place for every entry
point (inference/estimators.py)."""

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.inference.api import GAMMA_METHODS, METHODS, fit_arrays
from bayes_modirl.inference.estimators import ESTIMATORS, SPARSE_ESTIMATORS, check_estimator
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit


def test_the_method_lists_come_from_the_table():
    assert METHODS == ("nuts", "gridwalk", "mle", "paper-ml", "paper-rml")
    assert GAMMA_METHODS == ("nuts", "mle")
    assert [k for k, e in ESTIMATORS.items() if e.hierarchical] == ["nuts", "vi"]
    assert list(SPARSE_ESTIMATORS) == ["laplace", "nuts", "mle"]


@pytest.mark.parametrize(
    ("method", "asked", "message"),
    [
        ("bogus", {}, "method must be one of nuts, gridwalk"),
        ("gridwalk", {"eta_free": True}, "needs a fixed --eta"),
        ("paper-ml", {"action_bias": True},
         "the action bias (--action-bias) is available with nuts, mle, vi, not with paper-ml"),
        ("mle", {"hierarchical": True},
         "a hierarchical fit (--hierarchical) is available with nuts, vi, not with mle"),
        ("vi", {}, "vi is for hierarchical fits (--hierarchical); a single or by-subject fit "
         "is available with nuts, gridwalk, mle, paper-ml, paper-rml, not with vi"),
        ("gridwalk", {"gamma_free": True}, "Gridwalk is a fixed-gamma method"),
        ("mle", {"sampler_options": True},
         "--draws/--warmup/--chains apply to nuts, gridwalk, vi, not mle"),
        ("gridwalk", {"sparse": True}, "method must be one of laplace, nuts, mle"),
    ],
)  # fmt: skip
def test_an_unsupported_combination_is_one_error(method, asked, message):
    with pytest.raises(InputError) as e:
        check_estimator(method, **asked)
    assert message in str(e.value)


def test_every_supported_combination_passes():
    for name, e in ESTIMATORS.items():
        check_estimator(
            name, eta_free=e.eta_free, action_bias=e.action_bias, gamma_free=e.gamma_free,
            hierarchical=not e.single, sampler_options=e.draws,
        )  # fmt: skip


@pytest.fixture(scope="module")
def steps():
    rng = np.random.default_rng(0)
    n = 40
    return pd.DataFrame(
        {
            "subject": "S01",
            "trial": 1,
            "step": np.arange(n),
            "action": rng.integers(0, 5, n),
            "s_target": rng.integers(0, 121, n),
            "s_obstacle": rng.integers(0, 121, n),
            "s_walkway": rng.integers(0, 121, n),
        }
    )


def test_python_and_the_command_line_raise_the_tables_error(steps, tmp_path, capsys):
    """The same refusal from fit_arrays, fit and the CLI, with the table's words."""
    F = np.zeros((10, 3, 5))
    with pytest.raises(InputError, match="a single or by-subject fit"):
        fit_arrays(F, np.zeros(10, int), method="vi")
    with pytest.raises(InputError, match=r"a hierarchical fit .* not with mle"):
        fit(steps, method="mle", hierarchical=True)
    with pytest.raises(InputError, match=r"a single or by-subject fit .* not with vi"):
        fit(steps, method="vi")
    path = tmp_path / "steps.csv"
    steps.to_csv(path, index=False)
    for argv, message in [
        (["--method", "vi"], "a single or by-subject fit"),
        (["--method", "mle", "--draws", "10"], "--draws/--warmup/--chains apply to nuts"),
        (["--method", "gridwalk"], "needs a fixed --eta"),
    ]:
        assert main(["fit", str(path), *argv]) == 2
        assert message in capsys.readouterr().err
