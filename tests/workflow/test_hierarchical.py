"""Hierarchical fits: population and subject recovery, groups, the saved DataTree."""

import json

import numpy as np
import pytest
import xarray as xr

from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.fit import fit
from bayes_modirl.workflow.simulate import simulate_study, write_study

GROUP_W = {"A": np.array([0.6, 0.2, 0.2]), "B": np.array([0.2, 0.2, 0.6])}


@pytest.fixture(scope="module")
def cohort(qtables):
    """Three subjects per group, two trials each; subject weights near the group's."""
    rng = np.random.default_rng(3)
    w = []
    for g in ("A", "B"):
        logits = np.log(GROUP_W[g]) + 0.15 * rng.standard_normal((3, 3))
        e = np.exp(logits)
        w.append(e / e.sum(axis=1, keepdims=True))
    w = np.concatenate(w)
    st = simulate_study(w, 30.0, n_subjects=6, n_trials=2, n_steps=300, seed=8, qtables=qtables)
    steps = st.steps.astype({"trial": str})
    steps["group"] = np.where(steps["subject"].isin(["S01", "S02", "S03"]), "A", "B")
    return steps, w, st


@pytest.fixture(scope="module")
def hfit(cohort, qtables):
    steps, _, _ = cohort
    return fit(steps, hierarchical=True, qtables=qtables, draws=250, warmup=250, chains=2, seed=1)


def test_subject_weights_recovered(hfit, cohort):
    _, w, _ = cohort
    subj = [f for f in hfit.fits if not f.subject.startswith("population")]
    z = np.array(
        [
            (np.array(f.summary["weights"]["mean"]) - w[i]) / np.array(f.summary["weights"]["sd"])
            for i, f in enumerate(subj)
        ]
    )
    assert np.all(np.abs(z) < 4), z.round(2)
    assert np.mean(np.abs(z) < 2) > 0.8


def test_population_weights_recovered_and_groups_differ(hfit):
    pops = {f.subject: f.summary for f in hfit.fits if f.subject.startswith("population")}
    assert set(pops) == {"population:A", "population:B"}
    for g, true in GROUP_W.items():
        s = pops[f"population:{g}"]["weights"]
        z = (np.array(s["mean"]) - true) / np.array(s["sd"])
        assert np.all(np.abs(z) < 3), (g, z)
    diff = hfit.datatree["posterior"].dataset["w_diff"].sel(contrast="B - A")
    # walkway matters more in B, the target less: the posterior says so clearly
    assert float((diff.sel(module="walkway") > 0).mean()) > 0.95
    assert float((diff.sel(module="target") < 0).mean()) > 0.95


def test_datatree_layout(hfit, tmp_path):
    dt = hfit.datatree
    post = dt["posterior"].dataset
    assert post["w"].dims == ("chain", "draw", "subject", "module")
    assert post["pop_w"].dims == ("chain", "draw", "group", "module")
    assert list(post["module"].values) == ["target", "obstacle", "walkway"]
    assert (
        dt["log_likelihood"].dataset["action_by_trial"].sizes["trial"] == 12
    )  # leave-one-trial-out
    assert "diverging" in dt["sample_stats"].dataset
    hfit.save(tmp_path)
    back = xr.open_datatree(tmp_path / "fit.nc", engine="h5netcdf")
    assert np.allclose(back["posterior"]["w"].values, post["w"].values)
    assert back.attrs["method"] == "nuts-hierarchical"


def test_unequal_lengths_are_masked(cohort, qtables):
    steps, _, _ = cohort
    short = steps[~((steps["subject"] == "S02") & (steps["step"] >= 100))]
    res = fit(short, hierarchical=True, qtables=qtables, draws=50, warmup=50, chains=1, seed=0)
    n = {f.subject: f.summary["n_steps"] for f in res.fits}
    assert n["S02"] == 300 + 100 - 200 and n["S01"] == 600


def test_dirichlet_population_runs(cohort, qtables):
    steps, _, _ = cohort
    res = fit(
        steps,
        hierarchical=True,
        population="dirichlet",
        qtables=qtables,
        draws=60,
        warmup=60,
        chains=1,
        seed=0,
    )
    assert "kappa" in res.datatree["posterior"].dataset
    assert len(res.fits) == 8


def test_cli_hierarchical_json(cohort, tmp_path, capsys):
    _, _, st = cohort
    write_study(st, tmp_path)
    (tmp_path / "subjects.csv").write_text(
        "subject,group\nS01,A\nS02,A\nS03,A\nS04,B\nS05,B\nS06,B\n"
    )
    code = main(
        [
            "fit",
            str(tmp_path / "steps.csv"),
            "--hierarchical",
            "--groups",
            str(tmp_path / "subjects.csv"),
            "--draws",
            "40",
            "--warmup",
            "40",
            "--chains",
            "1",
            "--json",
        ]
    )
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["method"] == "nuts-hierarchical"
    assert [f["subject"] for f in res["fits"]][-2:] == ["population:A", "population:B"]
    assert all(f["eta"]["mean"] > 0 for f in res["fits"])


def test_cohort_log_likelihood_matches_numpy_reference():
    """The model's factor equals a per-step NumPy log-softmax, padding excluded, in float32."""
    from scipy.special import log_softmax

    from bayes_modirl.inference.hierarchical import action_logits, masked_log_likelihood

    rng = np.random.default_rng(0)
    S, T, N, A = 3, 400, 3, 5
    F = rng.normal(0, 3, (S, T, N, A)).astype(np.float32)
    beta = rng.uniform(1, 40, (S, N))
    actions = rng.integers(0, A, (S, T))
    mask = np.arange(T)[None, :] < np.array([[400], [250], [17]])
    ref_logits = np.einsum("stna,sn->sta", F.astype(np.float64), beta)
    ref = np.take_along_axis(log_softmax(ref_logits, -1), actions[..., None], -1)[..., 0]
    ref_total = ref[mask].sum()
    logits = action_logits(F, beta.astype(np.float32))
    np.testing.assert_allclose(np.asarray(logits), ref_logits, rtol=1e-5, atol=1e-3)
    got = float(masked_log_likelihood(logits, actions, mask))
    # float32 per-step terms: the total is accurate to ~1e-6 relative, not to the cancellation
    # error of large sums (which would be ~1e-2 relative here)
    assert abs(got - ref_total) < 1e-5 * abs(ref_total) + 1e-2, (got, ref_total)
    # padding really is excluded: changing padded actions changes nothing
    other = np.where(mask, actions, (actions + 1) % A)
    assert float(masked_log_likelihood(logits, other, mask)) == got


def test_sampler_trouble_is_one_warning_per_fit(cohort, qtables):
    """Subjects share the chains: their problems come as one warning, not one per subject."""
    import warnings

    from bayes_modirl.inference import SamplerWarning

    steps, _, _ = cohort
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        res = fit(steps, hierarchical=True, qtables=qtables, draws=20, warmup=20, chains=2)
    trouble = [r for r in record if issubclass(r.category, SamplerWarning)]
    assert len(trouble) == 1, [str(r.message)[:80] for r in trouble]
    assert "ESS" in str(trouble[0].message)
    # each subject's summary still lists its own problems
    assert all(f.summary["diagnostics"]["warnings"] for f in res.fits)
