"""The population model over sparse walkers' likelihoods in their Laplace form
(inference/sparse_cohort.py): the map to the cohort's coordinates and the population
recovered from known normal likelihoods."""

import numpy as np
import pytest

from bayes_modirl.inference.cohort import Laplace, subject_parameters, zero_sum_basis
from bayes_modirl.inference.hierarchical import CohortDesign, CohortModel
from bayes_modirl.inference.nuts_core import NutsSettings
from bayes_modirl.inference.sparse_cohort import cohort_coordinates, run_sparse_hierarchical


@pytest.mark.parametrize("bias", [False, True])
def test_cohort_coordinates_map_the_sparse_fits_coordinates_to_psi(bias):
    """The sparse fit's x (log-ratios to the last weight, log η, the bias's first A − 1)
    mapped by M gives the ψ whose ``subject_parameters`` are the same weights, η and
    bias; M is invertible."""
    rng = np.random.default_rng(0)
    N, A = 3, 5
    w = rng.dirichlet(np.ones(N))
    eta = 23.0
    b = rng.normal(size=A)
    b -= b.mean()
    x = np.concatenate([np.log(w[:-1] / w[-1]), [np.log(eta)], b[:-1] if bias else []])
    M = cohort_coordinates(N, A, bias)
    assert M.shape == (len(x), len(x)) and abs(np.linalg.det(M)) > 1e-6
    log_beta, back = subject_parameters((M @ x)[None], N, A, None, bias)
    np.testing.assert_allclose(log_beta[0], np.log(w) + np.log(eta), rtol=1e-6)
    if bias:
        np.testing.assert_allclose(back[0], b, atol=1e-6)
    else:
        assert back is None


def _walkers(rng, S, mu, tau, log_eta, sd):
    """Walkers' ψ drawn from a logistic-normal population (clr means ``mu``, spread
    ``tau``), each seen through a normal likelihood of sd ``sd`` about its ψ."""
    N = len(mu)
    V = zero_sum_basis(N)
    clr = mu + tau * rng.standard_normal((S, N))
    psi = np.column_stack([clr @ V, log_eta + 0.1 * rng.standard_normal(S)])
    cov = np.broadcast_to(np.diag(np.full(N, sd**2)), (S, N, N)).copy()
    loc = psi + sd * rng.standard_normal(psi.shape)
    return psi, Laplace(loc, cov)


def test_the_population_is_recovered_from_known_normal_likelihoods():
    """Twelve walkers around weights (0.5, 0.3, 0.2) and η = 30, each known to sd 0.25 in
    ψ: the population's weights and η within 3 posterior sd of the truth, the walkers'
    weights nearer their truth pooled than alone, and no divergences."""
    rng = np.random.default_rng(3)
    truth = np.array([0.5, 0.3, 0.2])
    mu = np.log(truth) - np.log(truth).mean()
    psi, laplace = _walkers(rng, 12, mu, 0.25, np.log(30.0), 0.25)
    dt = run_sparse_hierarchical(
        laplace, n_actions=5, n_steps=np.full(12, 300),
        design=CohortDesign(modules=["walkway", "target", "obstacle"]),
        model=CohortModel(), sampler=NutsSettings(warmup=400, draws=400, chains=2), seed=1,
    )  # fmt: skip
    assert dt.attrs["method"] == "sparse-hierarchical"
    assert dt.attrs["likelihood"] == "sparse-laplace"
    post = dt["posterior"].dataset
    pop_w = post["pop_w"].values[..., 0, :].reshape(-1, 3)
    z = (pop_w.mean(0) - truth) / pop_w.std(0)
    assert np.all(np.abs(z) < 3), z
    log_eta = np.log(post["pop_eta"].values.ravel())
    assert abs(log_eta.mean() - np.log(30.0)) < 3 * log_eta.std()
    assert int(dt["sample_stats"].dataset["diverging"].sum()) == 0
    # pooling: the walkers' posterior mean weights (in ψ) are nearer their true ones
    # than their own likelihoods' modes are, on average
    V = zero_sum_basis(3)
    w = post["w"].values.reshape(-1, 12, 3)
    pooled = np.log(w).mean(0) @ V
    own = laplace.loc[:, :2]
    assert np.mean((pooled - psi[:, :2]) ** 2) < 0.8 * np.mean((own - psi[:, :2]) ** 2)
    np.testing.assert_array_equal(dt["constant_data"].dataset["model_steps"].values, 300)
