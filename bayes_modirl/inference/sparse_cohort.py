r"""Hierarchical fits of sparse recordings: the population model over each walker's likelihood.

A walker's sparse likelihood (:mod:`~bayes_modirl.inference.latent`,
:mod:`~bayes_modirl.inference.tracking`) needs its own nuisances — the gait, the walking
speed and with it the step counts, the lattice's offsets, the filtered body path, the
tracker noise — which the single fit
(:func:`~bayes_modirl.inference.sparse_fit.fit_walker`) profiles walker by walker. The
cohort keeps them so: each walker is fitted alone first, and its likelihood of the
parameters the population speaks of is then taken in its Laplace form, a normal in the
walker's cohort coordinates ψ (:mod:`~bayes_modirl.inference.cohort`: the centred
log-ratios of its weights, ``log η`` and the bias in a zero-sum basis),

.. math::

    \log p(y_s \mid ψ_s) \approx -\tfrac12 (ψ_s - \hat ψ_s)^\top Σ_s^{-1} (ψ_s - \hat ψ_s),

with the tracker noise integrated out (the marginal of the normal in ψ and ``log σ``) and
the mode and curvature found under the weak normal prior of
:func:`~bayes_modirl.inference.cohort.subject_laplace` (sd
:data:`~bayes_modirl.inference.cohort.LAPLACE_PRIOR_SCALE` in ψ), which keeps a weight the
data cannot bound finite (:func:`walker_laplace`). This is the single sparse fit's own
approximation (its default draws come from the same normal, less the weak prior), now
under the population model of :mod:`~bayes_modirl.inference.hierarchical` — the same
sites, priors, groups and contrasts (:func:`sparse_cohort_model`), sampled by NUTS in the
coordinates the normals whiten exactly (:func:`run_sparse_hierarchical`). A walker far from
normal in ψ (a weight on the simplex's boundary with little data) is then summarised by
its normal, which the walker's own warnings say.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np
import numpyro
import xarray as xr
from arviz_base import from_dict
from jax.typing import ArrayLike

from bayes_modirl.errors import FitError
from bayes_modirl.inference.cohort import (
    LAPLACE_PRIOR_SCALE,
    Laplace,
    Whitening,
    laplace_centre,
    laplace_covariance,
    subject_blocks,
    zero_sum_basis,
)
from bayes_modirl.inference.hierarchical import (
    COHORT_NUTS,
    CohortDesign,
    CohortModel,
    GroupPopulation,
    SamplerStart,
    cohort_draws,
    laplace_start,
    posterior_labels,
    subject_coordinates,
    subject_sites,
)
from bayes_modirl.inference.nuts_core import NutsSettings

__all__ = [
    "cohort_coordinates",
    "run_sparse_hierarchical",
    "sparse_cohort_model",
    "walker_laplace",
]


def cohort_coordinates(n_modules: int, n_actions: int, action_bias: bool) -> np.ndarray:
    """The linear map from a sparse fit's coordinates to the cohort's ψ.

    The sparse fit (:func:`~bayes_modirl.inference.latent.fit_latent_map`) moves in the
    weights' log-ratios to the last (N − 1), ``log η`` and the bias's first A − 1
    components (the last is minus their sum), the noise left out; the cohort in the
    weights' centred log-ratios in the orthonormal zero-sum basis ``V``, ``log η`` and the
    bias in the zero-sum basis of the actions.

    Returns
    -------
    numpy.ndarray, shape (K, K)
        ``ψ = M x``; invertible.
    """
    N, A = n_modules, n_actions
    pad = np.vstack([np.eye(N - 1), np.zeros((1, N - 1))])  # log w up to a constant
    blocks = [zero_sum_basis(N).T @ pad, np.ones((1, 1))]
    if action_bias:
        blocks.append(zero_sum_basis(A).T @ np.vstack([np.eye(A - 1), -np.ones((1, A - 1))]))
    K = sum(b.shape[0] for b in blocks)
    M = np.zeros((K, K))
    k = 0
    for b in blocks:
        M[k : k + b.shape[0], k : k + b.shape[1]] = b
        k += b.shape[0]
    return M


def walker_laplace(
    arrays: Any,
    estimate: dict[str, Any],
    *,
    action_bias: bool,
    sigma: float | tuple[float, float] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """One walker's sparse likelihood as a normal in its cohort coordinates ψ.

    The mode of the likelihood times the weak prior (normal, sd
    :data:`~bayes_modirl.inference.cohort.LAPLACE_PRIOR_SCALE`, about equal weights at η =
    10 and no bias) in the sparse fit's coordinates, started at its estimate, and the
    inverse curvature there, mapped to ψ (:func:`cohort_coordinates`), the noise's
    coordinate integrated out.

    Parameters
    ----------
    arrays
        The walker's final likelihood arrays
        (:class:`~bayes_modirl.inference.latent.LatentArrays` or
        :class:`~bayes_modirl.inference.tracking.TrackingArrays`).
    estimate
        Its maximum-likelihood estimate (:func:`~bayes_modirl.inference.latent.fit_latent_map`,
        with ``x``).
    action_bias, sigma
        As the estimate was fitted (``sigma`` ``None``: inferred).

    Returns
    -------
    loc : numpy.ndarray, shape (K,)
    cov : numpy.ndarray, shape (K, K)

    Raises
    ------
    FitError
        When the curvature is not finite.
    """
    from bayes_modirl.inference.latent import likelihood_objective
    from bayes_modirl.inference.optimise import lbfgs

    N, A = arrays.F.shape[1:]
    M = cohort_coordinates(N, A, action_bias)
    x0 = np.asarray(estimate["x"], float)
    core = np.array([i for i in range(len(x0)) if not (sigma is None and i == N)])
    centre = np.linalg.solve(M, laplace_centre(N, len(core), True))  # in x
    precision = M.T @ M / LAPLACE_PRIOR_SCALE**2  # the weak prior's, in x
    value_and_grad, hessian = likelihood_objective(arrays, bias=action_bias, sigma=sigma)

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        v, g = value_and_grad(x)
        r = x[core] - centre
        g = g.copy()
        g[core] += precision @ r
        return v + 0.5 * float(r @ precision @ r), g

    x = lbfgs(objective, x0).x
    H = hessian(x)
    H[np.ix_(core, core)] += precision
    if not np.all(np.isfinite(H)):
        raise FitError("the walker's likelihood has no finite curvature at its mode")
    cov_x = laplace_covariance(H[None])[0]
    cov = M @ cov_x[np.ix_(core, core)] @ M.T
    return M @ x[core], 0.5 * (cov + cov.T)


def sparse_cohort_model(
    loc: ArrayLike,
    precision: ArrayLike,
    group: ArrayLike,
    whitening: Whitening,
    *,
    n_modules: int,
    n_actions: int,
    n_groups: int = 1,
    population: str = "logistic-normal",
    action_bias: bool = False,
    noncentred: tuple[str, ...] = (),
) -> None:
    """NumPyro model of a cohort of sparse recordings: the population model of
    :func:`~bayes_modirl.inference.hierarchical.hierarchical_model` (η free) over each
    walker's likelihood in its Laplace form.

    Parameters
    ----------
    loc : array_like, shape (S, K)
    precision : array_like, shape (S, K, K)
        Every walker's normal in ψ (:func:`walker_laplace`; the inverse of its ``cov``).
    group : array_like of int, shape (S,)
    whitening : Whitening
        Of the centred coordinates (exact here: the likelihood is the normal).
    n_modules, n_actions, n_groups, population, action_bias, noncentred
        Static; as for ``hierarchical_model``.

    Notes
    -----
    The sites of ``hierarchical_model`` with ``counts``; the likelihood enters as the
    factor ``walker_likelihood``.
    """
    loc = jnp.asarray(loc)
    S = loc.shape[0]
    N, A = n_modules, n_actions
    group = jnp.asarray(group)
    pop = GroupPopulation(N, A, group, n_groups, population, True, action_bias, None, loc.dtype)
    blocks = subject_blocks(N, A, eta_free=True, action_bias=action_bias)
    theta = subject_coordinates(pop, blocks, whitening, noncentred, S, loc.dtype)
    subject_sites(theta, N, A, None, action_bias)
    d = theta - loc
    numpyro.factor(
        "walker_likelihood", -0.5 * jnp.einsum("sk,skj,sj->", d, jnp.asarray(precision), d)
    )


def run_sparse_hierarchical(
    laplace: Laplace,
    *,
    n_actions: int,
    n_steps: np.ndarray,
    design: CohortDesign,
    model: CohortModel | None = None,
    sampler: NutsSettings = COHORT_NUTS,
    seed: int = 0,
    progress: bool = False,
) -> xr.DataTree:
    """Sample :func:`sparse_cohort_model` with NUTS and return an ArviZ DataTree.

    Parameters
    ----------
    laplace : Laplace
        Every walker's normal in ψ, ``loc`` (S, K) and ``cov`` (S, K, K)
        (:func:`walker_laplace`).
    n_actions : int
        A.
    n_steps : numpy.ndarray of int, shape (S,)
        Every walker's model steps (its views' step count).
    design : CohortDesign
        Groups and labels (``modules`` needed; ``trial`` unused).
    model : CohortModel, optional
        The population model, the action bias, the centring (η is free).
    sampler, seed, progress
        NUTS's settings, the seed, a progress bar over the chains.

    Returns
    -------
    xarray.DataTree
        ``posterior`` with the sites of
        :func:`~bayes_modirl.inference.hierarchical.run_hierarchical`'s, ``sample_stats``,
        ``constant_data`` (``group``, ``model_steps``, ``laplace_loc``, ``laplace_cov``); the root's
        attributes say ``method = "sparse-hierarchical"`` and ``likelihood =
        "sparse-laplace"``.
    """
    from bayes_modirl.inference._datatree import fit_attrs

    model = model or CohortModel()
    if model.eta is not None:
        raise FitError("a sparse cohort infers every walker's eta (no fixed eta)")
    loc = np.asarray(laplace.loc, float)
    S, K = loc.shape
    modules = list(design.modules or [])
    N = len(modules)
    group = np.zeros(S, int) if design.group is None else np.asarray(design.group, int)
    groups = list(design.groups) if design.groups is not None else ["all"]
    subjects = list(design.subjects) if design.subjects is not None else [
        f"S{i + 1:02d}" for i in range(S)
    ]  # fmt: skip
    noncentred, whitening, start = laplace_start(laplace, group, N, n_actions, model)
    precision = np.linalg.inv(laplace.cov)
    precision = 0.5 * (precision + np.swapaxes(precision, 1, 2))
    kwargs = {
        "n_modules": N,
        "n_actions": n_actions,
        "n_groups": len(groups),
        "population": model.population,
        "action_bias": bool(model.action_bias),
        "noncentred": noncentred,
    }
    args = (loc.astype(np.float32), precision.astype(np.float32), group, whitening)
    first = SamplerStart(sparse_cohort_model, args, kwargs, S, noncentred, 0, **start)
    samples, stats, run_attrs = cohort_draws(first, sampler, None, seed, 0, progress)
    post, dims, coords = posterior_labels(samples, subjects, groups, modules, n_actions, model)
    coords["coordinate"] = np.arange(K)
    coords["coordinate_"] = np.arange(K)
    dims |= {"laplace_loc": ["subject", "coordinate"], "model_steps": ["subject"]}
    dims |= {"laplace_cov": ["subject", "coordinate", "coordinate_"]}
    run_attrs = {k: v for k, v in run_attrs.items() if k != "method"}
    attrs = fit_attrs(
        "sparse-hierarchical",
        tuple(modules),
        population=model.population,
        eta=None,
        action_bias=bool(model.action_bias),
        noncentred=",".join(noncentred) or "none",
        likelihood="sparse-laplace",
        seed=seed,
        **run_attrs,
    )
    data = {
        "posterior": post,
        "sample_stats": {k: np.asarray(v) for k, v in stats.items()},
        "constant_data": {
            "group": group,
            "model_steps": np.asarray(n_steps, int),
            "laplace_loc": loc,
            "laplace_cov": laplace.cov,
        },
    }
    return from_dict(data, coords=coords, dims=dims, attrs={"/": attrs})
