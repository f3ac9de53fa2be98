"""Reproducibility: the same seed gives identical results, another seed different ones, and
every output records its seed and the versions of the package and its libraries."""

import json

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.provenance import package_versions
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit, load_fit
from bayes_modirl.workflow.simulate import simulate_study, write_study

VERSION_ATTRS = ("bayes_modirl_version", "jax_version", "numpyro_version", "arviz_version")


@pytest.fixture(scope="module")
def steps(qtables):
    study = simulate_study(
        [[0.5, 0.3, 0.2], [0.2, 0.3, 0.5]],
        20.0,
        n_subjects=2,
        n_trials=1,
        n_steps=40,
        seed=31,
        qtables=qtables,
    )
    return study.steps


def _fit(steps, qtables, seed, **kw):
    return fit(steps, seed=seed, qtables=qtables, **kw)


def _numbers(result):
    """The JSON output without fit times."""
    out = result.to_json()
    for f in out["fits"]:
        f.pop("seconds")
    return out


CASES = {
    "nuts": {"method": "nuts", "draws": 100, "warmup": 100, "chains": 2},
    "gridwalk": {"method": "gridwalk", "eta": 20.0, "draws": 500},
    "mle": {"method": "mle"},
    "hierarchical": {"hierarchical": True, "eta": 20.0, "draws": 20, "warmup": 20, "chains": 1},
}


@pytest.mark.parametrize("case", list(CASES))
def test_same_seed_same_results_other_seed_other_results(steps, qtables, case, tmp_path):
    options = CASES[case]
    a, b = (_fit(steps, qtables, 7, **options) for _ in range(2))
    assert _numbers(a) == _numbers(b)
    # saved and reloaded, the fit reproduces its summaries (see also test_safe_outputs)
    a.save(tmp_path)
    assert load_fit(tmp_path).to_json() == json.loads(json.dumps(a.to_json()))
    trees = [r.datatree if r.datatree is not None else r.fits[0].datatree for r in (a, b)]
    group = "point_estimate" if case == "mle" else "posterior"
    for name, values in trees[0][group].dataset.data_vars.items():
        np.testing.assert_array_equal(values.values, trees[1][group].dataset[name].values)
    other = _fit(steps, qtables, 8, **options)
    if case == "mle":  # deterministic: the seed is recorded but changes nothing
        assert _numbers(other)["fits"] == _numbers(a)["fits"]
    else:
        assert _numbers(other)["fits"] != _numbers(a)["fits"]
    # the seed and the versions are recorded in the JSON and the DataTree
    assert _numbers(a)["seed"] == 7 and _numbers(other)["seed"] == 8
    assert _numbers(a)["versions"] == package_versions()
    assert trees[0].attrs["seed"] == 7
    assert all(trees[0].attrs[k] for k in VERSION_ATTRS)


def test_the_simulator_is_reproducible(qtables, tmp_path):
    runs = [
        simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=50, seed=s, qtables=qtables)
        for s in (4, 4, 5)
    ]
    for table in ("trajectories", "layout", "steps"):
        pd.testing.assert_frame_equal(getattr(runs[0], table), getattr(runs[1], table))
        assert not getattr(runs[0], table).equals(getattr(runs[2], table))
    write_study(runs[0], tmp_path / "a")
    write_study(runs[1], tmp_path / "b")
    for name in ("trajectories.csv", "layout.csv", "steps.csv", "truth.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    truth = json.loads((tmp_path / "a" / "truth.json").read_text())
    assert truth["seed"] == 4 and truth["versions"] == package_versions()


def test_saved_outputs_record_seed_and_versions(steps, qtables, tmp_path, capsys):
    path = tmp_path / "steps.csv"
    steps.to_csv(path, index=False)
    out = tmp_path / "fit"
    assert (
        main(["fit", str(path), "--method", "mle", "--seed", "3", "--json", "--out", str(out)]) == 0
    )
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((out / "fit.json").read_text())
    assert printed["seed"] == saved["seed"] == 3
    assert saved["versions"]["jax"] == package_versions()["jax"]
    assert set(package_versions()) >= {
        "python",
        "bayes_modirl",
        "numpy",
        "scipy",
        "jax",
        "numpyro",
        "arviz",
    }
