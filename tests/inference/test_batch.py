"""Batched estimators against their single-fit counterparts and independent references.

Each batched estimator must return, data set by data set, what the single fit returns:
the optimisers to within their tolerance, Gridwalk the same chains, NUTS draws from the
same posterior (checked against the enumerated grid posterior on a fine grid).
"""

import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.inference import (
    fit_mle,
    fit_paper_ml,
    grid_posterior,
    gridwalk_arguments,
    run_gridwalk,
)
from bayes_modirl.inference.batch import check_batch, map_chunks
from bayes_modirl.inference.gridwalk import run_gridwalk_batch
from bayes_modirl.inference.mle import fit_mle_batch
from bayes_modirl.inference.nuts_batch import run_nuts_batch
from bayes_modirl.inference.nuts_core import NutsSettings
from bayes_modirl.inference.paper_ml import fit_paper_ml_batch
from tests.inference.synthetic import dataset

ETA = 30.0
#: interior weights, weights on an edge and a vertex: the MLE of a zero weight is often on
#: the simplex boundary, where the two optimisers reach the optimum differently
TRUE_W = [(0.5, 0.3, 0.2), (0.0, 0.4, 0.6), (0.7, 0.0, 0.3), (0.0, 0.0, 1.0), (0.2, 0.2, 0.6)]


@pytest.fixture(scope="module")
def batch():
    data = [dataset(seed, 300, w, ETA) for seed, w in enumerate(TRUE_W)]
    F = np.stack([d[0] for d in data])
    actions = np.stack([d[1] for d in data])
    return F, actions


def test_mle_batch_equals_single_fits(batch):
    F, actions = batch
    est = fit_mle_batch(F, actions, eta=ETA, chunk=2)  # chunks of 2: padding is exercised
    assert est.converged.all()
    on_boundary = 0
    for b in range(len(F)):
        single = fit_mle(F[b], actions[b], eta=ETA)
        assert single.converged
        # same optimum: the objective agrees to round-off, the weights to the tolerance
        # with which each optimiser approaches a boundary optimum (about 1e-7)
        assert est.details["log_likelihood"][b] == pytest.approx(single.log_likelihood, rel=1e-6)
        np.testing.assert_allclose(est.w[b], single.w, atol=1e-6)
        on_boundary += int(np.any(est.w[b] == 0))
        interior = est.w[b] > 0
        if interior.all():
            np.testing.assert_allclose(est.w_sd[b], single.w_sd, rtol=1e-4)
    assert on_boundary >= 1  # the comparison covered boundary optima


def test_mle_batch_with_free_eta_and_a_prior(batch):
    F, actions = batch
    for eta, alpha in ((None, 1.0), (ETA, 3.0)):
        est = fit_mle_batch(F[:3], actions[:3], eta=eta, alpha=alpha)
        for b in range(3):
            single = fit_mle(F[b], actions[b], eta=eta, alpha=alpha)
            np.testing.assert_allclose(est.w[b], single.w, atol=1e-6)
            assert est.eta[b] == pytest.approx(single.eta, rel=1e-6)
        assert est.method == ("map" if alpha > 1 else "mle")


def test_mle_batch_padding_is_ignored(batch):
    F, actions = batch
    T = F.shape[1]
    F_pad = np.concatenate([F, np.ones((len(F), 50, *F.shape[2:]))], axis=1)
    actions_pad = np.concatenate([actions, np.zeros((len(F), 50), int)], axis=1)
    mask = np.arange(T + 50) < T
    padded = fit_mle_batch(F_pad, actions_pad, eta=ETA, mask=np.tile(mask, (len(F), 1)))
    plain = fit_mle_batch(F, actions, eta=ETA)
    np.testing.assert_allclose(padded.w, plain.w, atol=1e-9)


@pytest.mark.parametrize("factorised", [False, True])
def test_paper_ml_batch_equals_single_fits(batch, factorised):
    F, actions = batch
    for regularised in (False, True):
        est = fit_paper_ml_batch(
            F, actions, eta=ETA, regularised=regularised, factorised=factorised
        )
        assert est.method == ("paper-rml" if regularised else "paper-ml")
        for b in range(len(F)):
            single = fit_paper_ml(
                F[b], actions[b], eta=ETA, regularised=regularised, factorised=factorised
            )
            assert single.converged and est.converged[b]
            np.testing.assert_allclose(est.w[b], single.w, atol=1e-8)
            assert est.details["multiplier"][b] == pytest.approx(single.multiplier, rel=1e-6)
            assert est.details["tangent_hessian_max_eigenvalue"][b] < 0


def test_gridwalk_batch_runs_the_single_fits_chains(batch):
    F, actions = batch
    settings = {"eta": ETA, "delta": 0.1, "draws": 300, "warmup": 50, "chains": 2}
    est = run_gridwalk_batch(F[:3], actions[:3], **gridwalk_arguments(seed=11, **settings))
    for b in range(3):
        dt = run_gridwalk(
            F[b],
            actions[b],
            **gridwalk_arguments(
                seed=11 + b, log_likelihood=False, posterior_predictive=False, **settings
            ),
        )
        w = dt["posterior"]["w"].values.reshape(-1, 3)
        np.testing.assert_allclose(est.w[b], w.mean(axis=0), atol=1e-6)
        np.testing.assert_allclose(est.w_sd[b], w.std(axis=0), atol=1e-6)


def test_nuts_batch_matches_the_enumerated_posterior(batch):
    F, actions = batch
    idx = [0, 4]  # interior truths: a posterior mean away from the faces
    sampler = NutsSettings(warmup=300, draws=500, chains=2)
    est = run_nuts_batch(F[idx], actions[idx], eta=ETA, sampler=sampler, seed=3)
    assert est.details["divergences"].sum() == 0
    for k, b in enumerate(idx):
        exact = grid_posterior(F[b], actions[b], eta=ETA, delta=0.01)
        # 1000 draws of a well-mixing chain: Monte Carlo error well below sd / 5
        assert np.all(np.abs(est.w[k] - exact.mean) < exact.sd / 5), (est.w[k], exact.mean)
        np.testing.assert_allclose(est.w_sd[k], exact.sd, rtol=0.25)


def test_check_batch_names_the_bad_data_set(batch):
    F, actions = batch
    bad = actions.copy()
    bad[2, 7] = 9
    with pytest.raises(InputError, match="data set 2: actions must lie in"):
        check_batch(F, bad)
    with pytest.raises(InputError, match=r"shape \(B, T, N, A\)"):
        check_batch(F[0], actions[0])
    with pytest.raises(InputError, match="actions must have shape"):
        check_batch(F, actions[:, :-1])


def test_map_chunks_pads_and_concatenates():
    seen = []

    def fn(x):
        seen.append(len(x))
        return {"double": 2 * x}

    out = map_chunks(fn, (np.arange(10),), chunk=4, multiple=3, progress=False)
    assert seen == [6, 6]  # chunk rounded up to a multiple of 3; the last one padded
    np.testing.assert_array_equal(out["double"], 2 * np.arange(10))


def test_every_chunk_is_fitted_in_float64(batch):
    F, actions = batch
    one = fit_mle_batch(F, actions, eta=ETA, chunk=len(F))
    chunked = fit_mle_batch(F, actions, eta=ETA, chunk=1)
    np.testing.assert_allclose(chunked.w, one.w, atol=1e-12)
    assert chunked.details["log_likelihood"].dtype == np.float64
