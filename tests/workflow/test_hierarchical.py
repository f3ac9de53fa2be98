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
    # the short chains of test_sampler_trouble_is_one_warning_per_fit: the same compiled
    # sampler (the padded arrays have the same shapes)
    res = fit(short, hierarchical=True, qtables=qtables, draws=20, warmup=20, chains=1, seed=0)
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
            "20",
            "--warmup",
            "20",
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
    """The model's factor on collapsed rows equals a per-step NumPy log-softmax over the
    unpadded steps, in float32, with and without an action bias."""
    from scipy.special import log_softmax

    from bayes_modirl.inference.cohort import (
        chosen_features,
        cohort_arrays,
        cohort_log_likelihood,
    )

    rng = np.random.default_rng(0)
    S, T, N, A = 3, 400, 3, 5
    # few distinct rows, so that the collapse groups many steps
    pool = rng.normal(0, 3, (40, N, A)).astype(np.float32)
    F = pool[rng.integers(0, 40, (S, T))]
    beta = rng.uniform(1, 40, (S, N))
    bias = rng.normal(0, 1, (S, A))
    bias -= bias.mean(axis=1, keepdims=True)
    actions = rng.integers(0, A, (S, T))
    mask = np.arange(T)[None, :] < np.array([[400], [250], [17]])
    data = cohort_arrays(F, actions, mask)
    assert data.n_rows < T  # collapsed
    assert data.counts.sum() == mask.sum()
    for b in (None, bias):
        ref_logits = np.einsum("stna,sn->sta", F.astype(np.float64), beta)
        if b is not None:
            ref_logits = ref_logits + b[:, None, :]
        ref = np.take_along_axis(log_softmax(ref_logits, -1), actions[..., None], -1)[..., 0]
        ref_subject = np.where(mask, ref, 0.0).sum(axis=1)
        for chosen in (None, chosen_features(data.F, data.counts)):
            got = np.asarray(
                cohort_log_likelihood(
                    data.F, data.counts, np.log(beta).astype(np.float32),
                    None if b is None else b.astype(np.float32), chosen=chosen,
                )
            )  # fmt: skip
            # float32 per-row terms: accurate to ~1e-6 relative, not to the cancellation
            # error of large sums (which would be ~1e-2 relative here)
            np.testing.assert_allclose(got, ref_subject, rtol=1e-5, atol=1e-2)
    # padding really is excluded: changing padded actions changes nothing
    other = np.where(mask, actions, (actions + 1) % A)
    np.testing.assert_array_equal(cohort_arrays(F, other, mask).counts, data.counts)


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


@pytest.mark.slow  # two cohort fits of 400 + 400 draws compared to their MCSE (about 50 s)
def test_centring_is_only_a_reparametrisation(cohort, qtables):
    """Centred (whitened) and non-centred subject coordinates sample the same posterior:
    population weights and η agree within a few Monte Carlo standard errors."""
    import arviz_stats as azs

    from bayes_modirl.inference.hierarchical import CohortModel, run_hierarchical
    from bayes_modirl.inference.nuts_core import NutsSettings
    from bayes_modirl.workflow.fit import subject_arrays

    steps, _, _ = cohort
    subjects = list(dict.fromkeys(steps["subject"]))
    F, actions, mask = subject_arrays(steps, qtables, subjects)
    fits = [
        run_hierarchical(
            F,
            actions,
            mask,
            model=CohortModel(noncentred=nc),
            seed=3,
            workers=0,
            sampler=NutsSettings(warmup=400, draws=400, chains=2, target_accept=0.95),
        )
        for nc in ((), ("weights", "eta"))
    ]
    assert [f.attrs["noncentred"] for f in fits] == ["none", "weights,eta"]
    for var in ("pop_w", "pop_eta", "w"):
        a, b = (f["posterior"].dataset[var] for f in fits)
        se = np.hypot(azs.mcse(a).values, azs.mcse(b).values)
        diff = np.abs(a.mean(("chain", "draw")).values - b.mean(("chain", "draw")).values)
        assert np.all(diff < 4 * se + 1e-3), (var, diff, se)


def test_cli_hierarchical_vi(cohort, tmp_path, capsys):
    """--method vi fits the cohort by SVI and reports the PSIS check; on this small cohort the
    approximation is poor and the fit says so."""
    import warnings

    from bayes_modirl.inference import SamplerWarning

    _, _, st = cohort
    write_study(st, tmp_path)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        code = main(
            [
                "fit", str(tmp_path / "steps.csv"), "--hierarchical", "--method", "vi",
                "--draws", "200", "--chains", "1", "--json",
            ]
        )  # fmt: skip
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["method"] == "vi-hierarchical"
    khat = res["fits"][0]["diagnostics"]["psis_khat"]
    assert khat == res["fits"][-1]["diagnostics"]["psis_khat"]
    if khat > 0.7:
        assert any("k-hat" in w for w in res["fits"][0]["diagnostics"]["warnings"])
        assert any(
            issubclass(r.category, SamplerWarning) and "k-hat" in str(r.message) for r in record
        )
    # the approximation's means are still in the right region
    pop = res["fits"][-1]["weights"]["mean"]
    assert abs(sum(pop) - 1) < 1e-5 and pop[0] > pop[1]
    assert main(["fit", str(tmp_path / "steps.csv"), "--method", "vi"]) == 2
    assert "for hierarchical fits" in capsys.readouterr().err


@pytest.mark.slow
def test_two_groups_of_thirty_recovered_and_a_difference_of_0_2_detected(qtables):
    """60 simulated subjects in two groups whose population weights differ by 0.2 (target
    and walkway): every population weight lies inside its 94 % interval, and the intervals
    of the two 0.2 differences exclude 0."""
    from bayes_modirl.inference.cohort import zero_sum_basis

    rng = np.random.default_rng(11)
    pop = {"A": np.array([0.5, 0.3, 0.2]), "B": np.array([0.3, 0.3, 0.4])}
    V = zero_sum_basis(3)
    w = []
    for g in ("A", "B"):
        # logistic-normal subjects around the group's median weights, spread 0.3
        eps = rng.standard_normal((30, 2)) @ V.T
        logits = np.log(pop[g]) + 0.3 * eps
        e = np.exp(logits)
        w.append(e / e.sum(axis=1, keepdims=True))
    w = np.concatenate(w)
    st = simulate_study(w, 30.0, n_subjects=60, n_trials=2, n_steps=300, seed=12, qtables=qtables)
    steps = st.steps.astype({"trial": str})
    steps["group"] = np.where(steps["subject"].isin([f"S{i:02d}" for i in range(1, 31)]), "A", "B")
    res = fit(steps, hierarchical=True, qtables=qtables, draws=500, warmup=500, chains=2, seed=0)
    fits = {f.subject: f.summary for f in res.fits}
    for g, truth in pop.items():
        s = fits[f"population:{g}"]["weights"]
        lo, hi = np.array(s["hdi_low"]), np.array(s["hdi_high"])
        assert np.all((lo < truth) & (truth < hi)), (g, lo, truth, hi)
    contrasts = {c["module"]: c for c in res.contrasts}
    assert contrasts["target"]["hdi_high"] < 0 < contrasts["walkway"]["hdi_low"]
    assert res.datatree["sample_stats"].dataset["diverging"].values.sum() == 0
