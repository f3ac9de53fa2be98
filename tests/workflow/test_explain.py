"""StudyFit.explain / bayes-modirl explain: the table against the model's softmax recomputed
from the exported Q-tables and the saved draws, every kind of fit, and steps that do not
belong to the fit."""

import numpy as np
import pandas as pd
import pytest

import bayes_modirl as bm
from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.simulate import simulate_study, write_study


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study(
        [0.5, 0.3, 0.2], 30.0, n_subjects=2, n_trials=2, n_steps=60, seed=3, qtables=qtables
    )


@pytest.fixture(scope="module")
def saved(study, tmp_path_factory):
    """A NUTS fit by subject saved with --out, its steps.csv and the exported Q-tables."""
    root = tmp_path_factory.mktemp("explain")
    write_study(study, root)
    args = ["--draws", "60", "--warmup", "60", "--chains", "2", "--by-subject"]
    assert main(["fit", str(root / "steps.csv"), *args, "--out", str(root / "fit")]) == 0
    assert main(["qtables", "--out", str(root / "q.csv")]) == 0
    return root


def test_the_cli_table_is_the_softmax_of_the_exported_qtables_and_the_saved_draws(saved):
    out = saved / "explained.csv"
    assert main(["explain", str(saved / "fit"), str(saved / "steps.csv"), "--out", str(out)]) == 0
    table = pd.read_csv(out)
    steps = pd.read_csv(saved / "steps.csv")
    assert len(table) == len(steps)
    # the Q-values as exported, looked up row by row
    q = pd.read_csv(saved / "q.csv").set_index(["module", "state", "action"])["q"]
    fit = bm.load_fit(saved / "fit")
    modules = list(fit.modules)
    for sub in fit.fits:
        post = sub.datatree["posterior"].dataset
        w = post["w"].stack(s=("chain", "draw")).transpose("s", "module").values
        eta = post["eta"].stack(s=("chain", "draw")).values
        b = post["action_bias"].stack(s=("chain", "draw")).transpose("s", "action").values
        mine = steps[steps["subject"] == sub.subject].reset_index(drop=True)
        rows = table[table["subject"] == sub.subject].reset_index(drop=True)
        for i in range(0, len(mine), 17):
            F = np.array([[q[(m, int(mine.loc[i, f"s_{m}"]), a)] for a in range(5)]
                          for m in modules])  # fmt: skip
            logits = eta[:, None] * (w @ F) + b
            p = np.exp(logits - logits.max(axis=1, keepdims=True))
            p = (p / p.sum(axis=1, keepdims=True)).mean(axis=0)
            np.testing.assert_allclose(rows.loc[i, [f"p_{a}" for a in range(5)]], p, rtol=1e-6)
            a = int(mine.loc[i, "action"])
            assert rows.loc[i, "p_chosen"] == pytest.approx(p[a], rel=1e-6)
            credit = (eta[:, None] * w).mean(axis=0) * (F[:, a] - F.mean(axis=1))
            got = rows.loc[i, [f"credit_{m}" for m in modules]].to_numpy(float)
            np.testing.assert_allclose(got, credit, rtol=1e-6, atol=1e-9)
            assert rows.loc[i, "driver"] in [*modules, "bias"]
    png = saved / "x.png"
    args = [str(saved / "fit"), str(saved / "steps.csv"), "--subject", "S01", "--trial", "1"]
    assert main(["plot", "explain", *args, "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000


def test_pooled_point_and_hierarchical_fits_explain_themselves(study, qtables):
    for kw in ({"method": "mle"}, {"hierarchical": True, "draws": 30, "warmup": 30, "chains": 1}):
        result = bm.fit(study.steps, qtables=qtables, **kw)
        table = result.explain(study.steps)
        assert len(table) == len(study.steps)
        assert np.allclose(table[[f"p_{a}" for a in range(5)]].sum(axis=1), 1.0)
        assert (table["surprise"] >= 0).all()
    text = repr(result)
    assert text.startswith("StudyFit: nuts-hierarchical, 3 fits") and "population" in text
    assert "<table" in result._repr_html_()


def test_steps_that_do_not_belong_to_the_fit_are_one_clear_error(saved, study, qtables):
    fit = bm.load_fit(saved / "fit")
    other = study.steps.assign(subject=study.steps["subject"].str.replace("S0", "X"))
    with pytest.raises(InputError, match="X1, X2 are not in the fit"):
        fit.explain(other)
    with pytest.raises(InputError, match="60 steps of S01"):
        fit.explain(study.steps[study.steps["trial"].astype(str) == "1"])
    with pytest.raises(InputError, match="s_target"):
        fit.explain(study.steps.drop(columns="s_target"))
    world = saved / "other.toml"
    assert main(["world", "--out", str(world)]) == 0
    world.write_text(world.read_text().replace("step_length = 0.133", "step_length = 0.2"))
    moved = saved / "moved"
    moved.mkdir()
    study.steps.to_csv(moved / "steps.csv", index=False)
    (moved / "steps.world.toml").write_text(world.read_text())
    with pytest.raises(InputError, match="another world"):
        fit.explain(moved / "steps.csv")


def test_sparse_free_gamma_and_file_qtables_fits_explain_themselves(qtables, tmp_path):
    """A sparse fit (its estimate, no draws), a fit with free γ (at its estimated γ: the
    probabilities differ from those at the world's γ) and a fit with Q-tables from a file
    (which explain needs to be given)."""
    from bayes_modirl.workflow.io import read_qtables_csv, write_qtables_csv
    from bayes_modirl.workflow.simulate import tracker_recording
    from tests.workflow.test_fit_sparse import QUIET

    one = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=1, n_steps=60, seed=3, qtables=qtables)
    rec = tracker_recording(one, QUIET, seed=3)
    sparse = bm.fit_sparse(rec, one.layout, method="mle", position="sample", qtables=qtables)
    table = sparse.explain(one.steps)
    s = sparse.fits[0].summary
    assert len(table) == 60 and s["weights"]["mean"] is not None
    assert np.allclose(table[[f"p_{a}" for a in range(5)]].sum(axis=1), 1.0)
    free = bm.fit(one.steps, method="mle", gamma="free", action_bias=False, qtables=qtables)
    fixed = bm.fit(one.steps, method="mle", action_bias=False, qtables=qtables)
    p_free, p_fixed = free.explain(one.steps)["p_chosen"], fixed.explain(one.steps)["p_chosen"]
    assert not np.allclose(p_free, p_fixed)
    write_qtables_csv(qtables, tmp_path / "q.csv")
    from_file = bm.fit(one.steps, method="mle", qtables=tmp_path / "q.csv")
    with pytest.raises(InputError, match="came from a file"):
        from_file.explain(one.steps)
    table = from_file.explain(one.steps, qtables=read_qtables_csv(tmp_path / "q.csv"))
    assert len(table) == 60
