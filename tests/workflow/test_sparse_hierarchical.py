"""The population model over sparse recordings (``fit_sparse(..., hierarchical=True)``,
``bayes-modirl fit-sparse --hierarchical``): each walker's Laplace form against its own
draws, the walkers' own fields, groups, resuming, saving and reloading, input errors."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import bayes_modirl as bm
from bayes_modirl.errors import InputError
from bayes_modirl.inference.cohort import zero_sum_basis
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.simulate import simulate_study, tracker_recording, write_study
from bayes_modirl.workflow.sparse import WALKER_FIELDS, fit_sparse
from bayes_modirl.world.tracker import Tracker

S, T, STEPS = 3, 2, 80


@pytest.fixture(scope="module")
def walkers(qtables):
    """Three walkers near weights (0.5, 0.3, 0.2), η = 30, recorded at 3.3 Hz; the
    fit's keywords with the lattice's offsets and the step counts known."""
    rng = np.random.default_rng(0)
    w = np.exp(np.log([0.5, 0.3, 0.2]) + 0.2 * rng.standard_normal((S, 3)))
    w /= w.sum(1, keepdims=True)
    study = simulate_study(w, 30.0, n_subjects=S, n_trials=T, n_steps=STEPS, seed=5,
                           qtables=qtables)  # fmt: skip
    rec = tracker_recording(study, Tracker(rate_hz=3.3, sway_m=0.0, noise_m=0.0), seed=5)
    kw = {
        "method": "laplace", "position": "sample", "sigma": 0.01, "qtables": qtables,
        "offsets": list(study.episodes.heading[:, 0]), "n_steps": [STEPS] * (S * T),
        "draws": 300, "warmup": 300, "chains": 2,
    }  # fmt: skip
    return study, rec, kw


@pytest.fixture(scope="module")
def cohort(walkers, tmp_path_factory):
    study, rec, kw = walkers
    folder = tmp_path_factory.mktemp("cohort")
    with pytest.warns(UserWarning):  # held-out checks of walks this short
        result = fit_sparse(rec, study.layout, hierarchical=True, checkpoint=folder, **kw)
    return result, folder


def _psi(post: xr.Dataset) -> np.ndarray:
    """Draws of a walker's cohort coordinates: Vᵀ log w, log η, V_Aᵀ b."""
    w = post["w"].values.reshape(-1, 3)
    b = post["action_bias"].values.reshape(len(w), -1)
    return np.column_stack(
        [np.log(w) @ zero_sum_basis(3), np.log(post["eta"].values.ravel()),
         b @ zero_sum_basis(b.shape[1])]
    )  # fmt: skip


def test_a_sparse_cohort_has_every_walker_and_its_population(cohort):
    """One view per walker with its own fit's sparse fields, one for the population;
    each walker's Laplace form is its own fit's Laplace draws' normal in ψ (means within
    a third of an sd, sds within 20 %), and the population's weights lie near the
    walkers'."""
    result, folder = cohort
    assert result.method == "sparse-hierarchical"
    assert [f.subject for f in result.fits] == ["S01", "S02", "S03", "population"]
    dt = result.datatree
    assert dt.attrs["likelihood"] == "sparse-laplace"
    for f in result.fits[:S]:
        assert set(WALKER_FIELDS) <= set(f.summary)
        assert f.summary["n_steps"] == T * STEPS
        assert [tr["n_steps"] for tr in f.summary["trials"]] == [STEPS] * T
        assert f.summary["gait_hz"] is None or f.summary["gait_hz"] > 0
    assert result.fits[-1].summary["n_steps"] == S * T * STEPS
    data = dt["constant_data"].dataset
    (saved,) = (folder / ".partial").glob("fit_S01-*.nc")
    with xr.open_datatree(saved, engine="h5netcdf") as own:
        psi = _psi(own["posterior"].dataset.load())
        np.testing.assert_allclose(own["cohort_laplace"].dataset["cov"].values,
                                   data["laplace_cov"].values[0])  # fmt: skip
    loc, cov = data["laplace_loc"].values[0], data["laplace_cov"].values[0]
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(psi.mean(0) - loc) < sd / 3)
    np.testing.assert_allclose(psi.std(0), sd, rtol=0.2)
    pop = np.array(result.fits[-1].summary["weights"]["mean"])
    own_w = np.array([f.summary["weights"]["mean"] for f in result.fits[:S]])
    assert np.all(own_w.min(0) - 0.1 < pop) and np.all(pop < own_w.max(0) + 0.1)


def test_groups_resume_from_the_walkers_fits_and_the_fit_reloads(cohort, walkers, monkeypatch,
                                                                 tmp_path):  # fmt: skip
    """With groups, the walkers are read back from the checkpoints (not fitted again),
    each group gets its population and the contrast is there; the saved fit reloads with
    the same summary, the walkers' own fields included."""
    import bayes_modirl.workflow.sparse as sparse

    first, folder = cohort
    study, rec, kw = walkers

    def refuse(*args, **kwargs):
        raise AssertionError("fitted again")

    monkeypatch.setattr(sparse, "fit_walker", refuse)
    groups = {"S01": "a", "S02": "a", "S03": "b"}
    result = fit_sparse(rec, study.layout, hierarchical=True, checkpoint=folder, groups=groups,
                        **kw)  # fmt: skip
    assert [f.subject for f in result.fits][-2:] == ["population:a", "population:b"]
    assert len(result.contrasts) > 0
    for a, b in zip(first.fits[:S], result.fits[:S], strict=True):
        assert {k: a.summary[k] for k in WALKER_FIELDS} == {k: b.summary[k] for k in WALKER_FIELDS}
    result.save(tmp_path / "out")
    back = bm.load_fit(tmp_path / "out")
    assert back.method == "sparse-hierarchical"
    pd.testing.assert_frame_equal(back.summary(), result.summary())
    assert back.to_json()["contrasts"] == result.to_json()["contrasts"]


def test_sparse_cohort_input_errors(walkers, tmp_path, capsys):
    study, rec, kw = walkers
    with pytest.raises(InputError, match="hierarchical"):
        fit_sparse(rec, study.layout, groups={"S01": "a"}, **kw)
    with pytest.raises(InputError, match="hierarchical"):
        fit_sparse(rec, study.layout, hierarchical=True, **{**kw, "method": "nuts"})
    rec.to_csv(tmp_path / "rec.csv", index=False)
    write_study(study, tmp_path)
    pd.DataFrame({"subject": ["S01"], "group": ["a"]}).to_csv(tmp_path / "g.csv", index=False)
    argv = ["fit-sparse", str(tmp_path / "rec.csv"), str(tmp_path / "layout.csv")]
    assert main([*argv, "--groups", str(tmp_path / "g.csv")]) != 0
    assert "hierarchical" in capsys.readouterr().err
    assert main([*argv, "--hierarchical", "--by-subject"]) != 0
    assert "choose one of --hierarchical and --by-subject" in capsys.readouterr().err
