"""Hierarchical models over subjects (and groups of subjects).

The data of S subjects are collapsed per subject to distinct feature rows with action counts
and padded to one row count R (:mod:`~bayes_modirl.inference.cohort`):

- ``F`` (N, A, S, R), ``counts`` (A, S, R), rows last;
- ``group`` (S,) int in ``[0, G)``: each group has its own population.

Two population models of the weights are offered.

``"logistic-normal"`` (default)
    ``μ_g ~ ZeroSumNormal(1)`` (N,), ``σ_g ~ HalfNormal(1)`` (N,),
    ``w_s = softmax(μ_{g(s)} + σ_{g(s)} ⊙ z_s)`` with ``z_s ~ ZeroSumNormal(1)`` (N,). The
    population weights reported are ``softmax(μ_g)``, the weights of the group's median
    subject. Softmax ignores a constant added to all logits; the zero-sum constraints remove
    that direction from μ and z.

``"dirichlet"``
    ``m_g ~ Dirichlet(1)``, ``κ_g ~ LogNormal(log 20, 1)``, ``w_s ~ Dirichlet(κ_g m_g)``;
    ``m_g`` are the population weights (the group's mean subject).

Inverse temperatures: fixed (one number for everyone) or ``log η_s ~ Normal(ν_{g(s)}, τ)``
with ``ν_g ~ Normal(log 10, 1.5)`` (the prior of the single-subject model on the log scale)
and ``τ ~ HalfNormal(0.5)``; the population value is ``exp(ν_g)``.

Intrinsic action preferences (``action_bias=True``): a zero-sum bias per action added to the
logits, per subject around its group's: ``β_g ~ ZeroSumNormal(1)`` (A,) (the single-subject
prior, :data:`~bayes_modirl.inference.model.ACTION_BIAS_SCALE`), ``ς_g ~ HalfNormal(0.5)``,
``b_s = β_{g(s)} + ς_{g(s)} ζ_s`` with ``ζ_s ~ ZeroSumNormal(1)`` (A,); the population value
is ``β_g`` (``pop_action_bias``).

**How the subjects are sampled.** Each subject's weights, η and bias are sampled in the
coordinates of :mod:`~bayes_modirl.inference.cohort` — the centred log-ratios of its
weights, ``log η`` and the bias in a zero-sum basis — in which the population densities
above are normal (Dirichlet: up to the Jacobian ``∏ w``). Each block is either *centred*,
whitened by the subject's own Laplace approximation (mode and inverse curvature of its
likelihood), or *non-centred* (``location + scale · ξ``), as the data decide
(:func:`~bayes_modirl.inference.cohort.choose_centring`: centred when subjects differ by
more than their data's noise). Both are exact changes of variables: the posterior is the
model's. The sampler's metric and the population parameters start from the Laplace
estimates (:func:`initial_inverse_mass`, :func:`initial_values`). For 200 subjects × 1,200
steps this takes NUTS from every draw at the maximum tree depth (1,023 leapfrog steps) to
about 30, with R-hat ≤ 1.01 (``docs/performance.md``).

Discount factors (``gamma_knots`` and ``gamma_coefficients`` given, the splines of
:class:`~bayes_modirl.inference.gamma_splines.GammaSplines`; ``F`` then holds module state indices):
every subject has its own γ per module, around its group's on the logit scale of γ's range
``[low, high]``, non-centred: ``λ_g ~ Normal(0, 1.5)`` (N,), ``ω_g ~ HalfNormal(0.5)`` (N,),
``ε_s ~ Normal(0, 1)`` (N,), ``γ_s = low + (high − low) · sigmoid(λ_{g(s)} + ω_{g(s)} ⊙ ε_s)``.
Normal(0, 1.5) on the logit scale puts a nearly flat prior on the population γ across the
range (the single-subject prior is uniform), and a spread of 0.5 lets subjects' horizons
differ by a factor of a few. The population value is ``pop_gamma`` =
``low + (high − low) · sigmoid(λ_g)``, the γ of the group's median subject. The whitening
then uses the features at the middle of the range.

Deterministic sites: ``pop_w`` (G, N), ``pop_eta`` (G,) when η is free, ``gamma`` (S, N) and
``pop_gamma`` (G, N) with free γ, and ``w_diff`` (G − 1, N) = ``pop_w[g] − pop_w[0]`` (each
group against the first) when G > 1.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import xarray as xr
from arviz_base import from_dict
from jax.typing import ArrayLike

from bayes_modirl.errors import InputError
from bayes_modirl.inference.cohort import (
    Laplace,
    Whitening,
    choose_centring,
    chosen_features,
    cohort_arrays,
    cohort_log_likelihood,
    conditional_whitening,
    logistic_normal_scale,
    split_coordinates,
    subject_blocks,
    subject_laplace,
    subject_parameters,
    zero_sum_basis,
)
from bayes_modirl.inference.gamma_splines import GammaSplines, free_gamma_attrs
from bayes_modirl.inference.model import ACTION_BIAS_SCALE, ETA_PRIOR
from bayes_modirl.inference.nuts_core import NutsSettings
from bayes_modirl.inference.vi import ViSettings

__all__ = [
    "COHORT_NUTS",
    "POPULATIONS",
    "CohortDesign",
    "CohortModel",
    "cohort_arguments",
    "hierarchical_model",
    "initial_inverse_mass",
    "initial_subject_values",
    "initial_values",
    "population_view",
    "run_hierarchical",
    "subject_view",
]

Population = Literal["logistic-normal", "dirichlet"]
#: Steps × chains × iterations below which the chains run in this process: a worker process
#: takes seconds to start and compile, which only pays on fits of more than ~20 s.
PARALLEL_MIN_WORK = 10_000_000
POPULATIONS: tuple[str, ...] = ("logistic-normal", "dirichlet")


def hierarchical_model(
    F: ArrayLike,
    counts: ArrayLike | None,
    group: ArrayLike,
    eta: ArrayLike | None = None,
    whitening: Whitening | None = None,
    chosen: ArrayLike | None = None,
    gamma: tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike] | None = None,
    *,
    n_groups: int = 1,
    population: Population = "logistic-normal",
    action_bias: bool = False,
    noncentred: tuple[str, ...] = (),
) -> None:
    """NumPyro model of a cohort: subject weights drawn from group populations.

    Parameters
    ----------
    F : array_like, shape (N, A, S, R)
        Every subject's distinct feature rows, rows last
        (:func:`~bayes_modirl.inference.cohort.cohort_arrays`); with free γ the module state
        indices (as numbers, constant over the action axis).
    counts : array_like, shape (A, S, R), or None
        How often each action was taken in each row; ``None`` samples the actions (one per
        row, for prior predictive draws; rows are then steps, ``F`` uncollapsed).
    group : array_like of int, shape (S,)
        Group index of each subject, in ``[0, n_groups)``.
    eta : float, optional
        Fixed inverse temperature of every subject; ``None`` infers subject values.
    whitening : Whitening, optional
        The subjects' whitening (:class:`~bayes_modirl.inference.cohort.Whitening`, arrays
        of shapes (S, K), (S, |I|, |J|), (S, |I|, |I|)): the centred coordinates ``ψ_I =
        loc_I + regression @ (ψ_J − loc_J) + scale_tril @ v``. Default: ``ψ_I = v``.
    chosen : array_like, shape (N, S, R), optional
        The summed features of the actions taken in each row
        (:func:`~bayes_modirl.inference.cohort.chosen_features`; not with free γ): a faster
        likelihood, the same numbers.
    gamma : (array_like, array_like, float, float), optional
        Knots (G_knots,) and spline coefficients (N, G_knots − 1, 4, S_max, A) of the
        Q-tables as functions of γ
        (:meth:`~bayes_modirl.inference.gamma_splines.GammaSplines.spline_arrays`) and the
        range ``(low, high)`` of γ: subject γ around a population γ per group (see the
        module docstring).
    n_groups : int
        Number of groups G (static: it shapes the model).
    population : {"logistic-normal", "dirichlet"}
        Population model of the weights (see the module docstring).
    action_bias : bool, default False
        Add subject action biases around a population bias per group (static).
    noncentred : tuple of str
        Blocks of the subjects' coordinates sampled non-centred (``"weights"``, ``"eta"``,
        ``"bias"``; static; see :func:`~bayes_modirl.inference.cohort.choose_centring`);
        the others are centred. A Dirichlet population's weights are always centred.

    Notes
    -----
    Sample sites: population parameters (``mu``, ``sigma`` or ``m``, ``kappa``),
    ``eta_nu``, ``eta_tau`` when η is free, ``pop_action_bias`` (G, A),
    ``action_bias_sigma`` (G,) with ``action_bias``; ``gamma_loc`` (G, N), ``gamma_spread``
    (G, N), ``gamma_z`` (S, N) with free γ; with ``counts``, the subjects' centred
    coordinates ``subject_v`` (S, |I|) (an improper flat site whose density the population
    and the likelihood give) and standard normal ``<block>_xi`` of the non-centred blocks;
    without, ``subject_weights`` (or ``subject_w``), ``subject_eta``, ``subject_bias`` drawn
    from the population and their concatenation ``subject_theta`` (S, K);
    deterministic ``w`` (S, N), ``eta`` (S,), ``pop_w``, ``pop_eta``, ``w_diff``,
    ``action_bias`` (S, A), ``gamma`` (S, N), ``pop_gamma`` (G, N). With ``counts`` the
    log-likelihood enters as the factor ``action``; without, ``action`` (S, R) is sampled.
    """
    F = jnp.asarray(F)
    N, A, S, _ = F.shape
    group = jnp.asarray(group)
    pop = GroupPopulation(
        N, A, group, n_groups, population, eta is None, action_bias, gamma, F.dtype
    )
    blocks = subject_blocks(N, A, eta_free=eta is None, action_bias=action_bias)
    if counts is None:  # prior predictive: subjects drawn from their populations
        parts = []
        with numpyro.plate("subject", S, dim=-1):
            for name in blocks:
                if name == "weights" and population == "dirichlet":
                    parts.append(jnp.log(numpyro.sample("subject_w", pop.dist(name))) @ pop.V)
                else:
                    parts.append(numpyro.sample(f"subject_{name}", pop.dist(name)))
        theta = numpyro.deterministic("subject_theta", jnp.concatenate(parts, axis=-1))
    else:
        theta = subject_coordinates(pop, blocks, whitening, noncentred, S, F.dtype)
    log_beta, b_s = subject_sites(theta, N, A, eta, action_bias)
    if gamma is not None:
        F = subject_gamma_features(F, gamma[0], gamma[1], pop.subject_gamma(S, F.dtype))
    if counts is None:
        z = jnp.einsum("nasr,sn->sra", F, jnp.exp(log_beta))
        if action_bias:
            z = z + b_s[:, None, :]
        numpyro.sample("action", dist.Categorical(logits=z))
    else:
        numpyro.factor(
            "action", jnp.sum(cohort_log_likelihood(F, counts, log_beta, b_s, chosen=chosen))
        )


def subject_sites(
    theta: jax.Array, n_modules: int, n_actions: int, eta: ArrayLike | None, action_bias: bool
) -> tuple[jax.Array, jax.Array | None]:
    """``log β`` (S, N) and the action biases (S, A) of the subjects' coordinates ψ
    (:func:`~bayes_modirl.inference.cohort.subject_parameters`), with the deterministic
    sites ``w``, ``eta`` (η free) and ``action_bias``."""
    log_beta, b_s = subject_parameters(theta, n_modules, n_actions, eta, action_bias)
    numpyro.deterministic("w", jax.nn.softmax(log_beta, axis=-1))
    if eta is None:
        numpyro.deterministic("eta", jnp.exp(jax.nn.logsumexp(log_beta, axis=-1)))
    if action_bias:
        numpyro.deterministic("action_bias", b_s)
    return log_beta, b_s


class GroupPopulation:
    """The group populations' sample sites, and each subject's population distributions.

    Sampling the sites is a side effect of construction (inside the model's trace):
    the weights' population, η's, the action bias's and γ's, with their deterministic
    summaries ``pop_w``, ``w_diff``, ``pop_eta``.
    """

    def __init__(
        self,
        N: int,
        A: int,
        group: jax.Array,
        n_groups: int,
        population: Population,
        eta_free: bool,
        action_bias: bool,
        gamma: tuple | None,
        dtype: Any,
    ) -> None:
        self.population, self.group, self.gamma = population, group, gamma
        self.V = V = jnp.asarray(zero_sum_basis(N), dtype)
        with numpyro.plate("group", n_groups, dim=-1):
            if population == "logistic-normal":
                mu = numpyro.sample("mu", dist.ZeroSumNormal(1.0, event_shape=(N,)))
                sigma = numpyro.sample("sigma", dist.HalfNormal(1.0).expand([N]).to_event(1))
                pop_w = jax.nn.softmax(mu, axis=-1)
            elif population == "dirichlet":
                self.m = numpyro.sample("m", dist.Dirichlet(jnp.ones(N)))
                self.kappa = numpyro.sample("kappa", dist.LogNormal(math.log(20.0), 1.0))
                pop_w = self.m
            else:
                raise ValueError(f"population must be one of {POPULATIONS}, got {population!r}")
            if eta_free:
                nu = numpyro.sample("eta_nu", dist.Normal(ETA_PRIOR[0], ETA_PRIOR[1]))
            if action_bias:
                pop_b = numpyro.sample(
                    "pop_action_bias", dist.ZeroSumNormal(ACTION_BIAS_SCALE, event_shape=(A,))
                )
                b_sigma = numpyro.sample("action_bias_sigma", dist.HalfNormal(0.5))
            if gamma is not None:
                normal = dist.Normal(0.0, 1.5).expand([N]).to_event(1)
                self.g_loc = numpyro.sample("gamma_loc", normal)
                spread = dist.HalfNormal(0.5).expand([N]).to_event(1)
                self.g_spread = numpyro.sample("gamma_spread", spread)
        numpyro.deterministic("pop_w", pop_w)
        if n_groups > 1:
            numpyro.deterministic("w_diff", pop_w[1:] - pop_w[:1])
        # the population's distribution of each block of a subject's coordinates ψ
        # (see bayes_modirl.inference.cohort): location, scale (a Cholesky factor or a spread)
        S = group.shape[0]
        self.blocks: dict[str, tuple[jax.Array, jax.Array]] = {}
        if population == "logistic-normal":
            self.blocks["weights"] = ((mu @ V)[group], logistic_normal_scale(sigma)[group])
        if eta_free:
            tau = numpyro.sample("eta_tau", dist.HalfNormal(0.5))
            numpyro.deterministic("pop_eta", jnp.exp(nu))
            self.blocks["eta"] = (nu[group, None], jnp.broadcast_to(tau, (S, 1)))
        if action_bias:
            V_A = jnp.asarray(zero_sum_basis(A), dtype)
            scale = jnp.broadcast_to(b_sigma[group, None], (S, A - 1))
            self.blocks["bias"] = ((pop_b @ V_A)[group], scale)

    def dist(self, name: str) -> dist.Distribution:
        """The population distribution of each subject's block ``name``."""
        if name == "weights" and self.population == "dirichlet":
            return dist.Dirichlet(self.kappa[self.group, None] * self.m[self.group])
        location, scale = self.blocks[name]
        if scale.ndim == 3:
            return dist.MultivariateNormal(location, scale_tril=scale)
        return dist.Normal(location, scale).to_event(1)

    def from_standard(self, name: str, xi: jax.Array) -> jax.Array:
        """A block's coordinates from standard normal ``xi`` (the non-centred form)."""
        location, scale = self.blocks[name]
        if scale.ndim == 3:
            return location + jnp.einsum("skj,sj->sk", scale, xi)
        return location + scale * xi

    def subject_gamma(self, S: int, dtype: Any) -> jax.Array:
        """Every subject's γ (S, N) about its group's, with the sites ``gamma_z``,
        ``pop_gamma`` and ``gamma``."""
        low, high = (jnp.asarray(x, dtype) for x in self.gamma[2:])
        N = self.g_loc.shape[-1]
        with numpyro.plate("subject_gamma", S, dim=-1):
            gz = numpyro.sample("gamma_z", dist.Normal(0.0, 1.0).expand([N]).to_event(1))
        width = high - low
        numpyro.deterministic("pop_gamma", low + width * jax.nn.sigmoid(self.g_loc))
        g = self.group
        return numpyro.deterministic(
            "gamma", low + width * jax.nn.sigmoid(self.g_loc[g] + self.g_spread[g] * gz)
        )


def subject_coordinates(
    pop: GroupPopulation,
    blocks: dict[str, tuple[int, int]],
    whitening: Whitening | None,
    noncentred: tuple[str, ...],
    S: int,
    dtype: Any,
) -> jax.Array:
    """The subjects' coordinates ψ (S, K): non-centred blocks from standard normals, the
    centred ones through the whitening, with the population's density as a factor."""
    noncentred, cen, nonc = split_coordinates(blocks, noncentred, pop.population)
    K = max(b for _, b in blocks.values())  # subject_dims
    theta = jnp.zeros((S, K), dtype)
    loc = jnp.zeros((S, K), dtype) if whitening is None else jnp.asarray(whitening.loc, dtype)
    if nonc:
        with numpyro.plate("subject", S, dim=-1):
            values = []
            for name in noncentred:
                d = blocks[name][1] - blocks[name][0]
                xi = numpyro.sample(f"{name}_xi", dist.Normal(0.0, 1.0).expand([d]).to_event(1))
                values.append(pop.from_standard(name, xi))
        theta = theta.at[:, jnp.asarray(nonc)].set(jnp.concatenate(values, axis=-1))
    log_pop = jnp.zeros(S, dtype)
    if cen:
        v = numpyro.sample(
            "subject_v", dist.ImproperUniform(dist.constraints.real_vector, (S,), (len(cen),))
        )
        theta_c = loc[:, jnp.asarray(cen)]
        if whitening is None:
            theta_c = theta_c + v
        else:
            theta_c = theta_c + jnp.einsum(
                "skj,sj->sk", jnp.asarray(whitening.scale_tril, dtype), v
            )
            if nonc:
                theta_c = theta_c + jnp.einsum(
                    "skj,sj->sk",
                    jnp.asarray(whitening.regression, dtype),
                    theta[:, jnp.asarray(nonc)] - loc[:, jnp.asarray(nonc)],
                )
        theta = theta.at[:, jnp.asarray(cen)].set(theta_c)
        for name, (a, b) in blocks.items():
            if name in noncentred:
                continue
            x = theta[:, a:b]
            if name == "weights" and pop.population == "dirichlet":
                # density of the clr coordinates: Dirichlet of w times the Jacobian ∏ w
                log_w = jax.nn.log_softmax(x @ pop.V.T, axis=-1)
                log_pop = log_pop + pop.dist(name).log_prob(jnp.exp(log_w)) + log_w.sum(-1)
            else:
                log_pop = log_pop + pop.dist(name).log_prob(x)
    numpyro.factor("subject_population", jnp.sum(log_pop))
    return theta


def initial_inverse_mass(
    laplace: Laplace,
    group: np.ndarray,
    blocks: dict[str, tuple[int, int]],
    noncentred: tuple[str, ...],
    population: Population,
) -> dict[tuple[str, ...], np.ndarray]:
    """Starting variances of the population parameters' metric, from the Laplace estimates.

    With many subjects the population's location is known to about the spread of the
    subjects' estimates over √S and its log-scales to about 1/√(2S): for 200 subjects
    posterior sds of 0.01 beside the subjects' whitened coordinates of sd 1. Started from
    the identity, NUTS's first adaptation window then needs trees of hundreds of leapfrog
    steps; started from these rough values it does not. Warm-up adapts them as usual.

    Returns
    -------
    dict
        ``{(site,): variances}`` on each site's unconstrained (flattened) scale.
    """
    group = np.asarray(group)
    G = int(group.max()) + 1
    n_g = np.maximum(np.bincount(group, minlength=G), 1).astype(float)

    def spread(name: str) -> np.ndarray:  # (G,) variance of the block's estimates per group
        a, b = blocks[name]
        out = np.ones(G)
        for g in range(G):
            x = laplace.loc[group == g, a:b]
            if len(x) > 1:
                out[g] = max(float(x.var(axis=0, ddof=1).mean()), 1e-6)
        return out

    def per_group(v: np.ndarray, d: int) -> np.ndarray:
        return np.repeat(v, d).astype(np.float64)

    N = blocks["weights"][1] + 1
    out = {}
    if population == "logistic-normal":
        out[("mu",)] = per_group(spread("weights") / n_g, N - 1)
        out[("sigma",)] = per_group(1.0 / (2.0 * n_g), N)
    else:
        out[("m",)] = per_group(spread("weights") / n_g, N - 1)
        out[("kappa",)] = per_group(2.0 / n_g, 1)
    if "eta" in blocks:
        out[("eta_nu",)] = per_group(spread("eta") / n_g, 1)
        if "eta" not in noncentred:
            out[("eta_tau",)] = np.array([1.0 / (2.0 * n_g.sum())])
    if "bias" in blocks:
        d = blocks["bias"][1] - blocks["bias"][0]
        out[("pop_action_bias",)] = per_group(spread("bias") / n_g, d)
        if "bias" not in noncentred:
            out[("action_bias_sigma",)] = per_group(1.0 / (2.0 * n_g), 1)
    return out


def initial_values(
    laplace: Laplace,
    group: np.ndarray,
    blocks: dict[str, tuple[int, int]],
    population: Population,
) -> dict[str, np.ndarray]:
    """Starting values of the population parameters, from the subjects' Laplace estimates.

    NUTS's default start draws every unconstrained parameter uniformly in (−2, 2): a
    population η of 1–7 for walkers near 30, say, with every subject's 1,200 steps pulling
    hard. The first warm-up iterations then need trees of hundreds of leapfrog steps to
    travel. Started at the estimates' group means and spreads, the population parameters
    begin in their typical set; the subjects' coordinates keep the default random start
    (the chains still start apart), which for whitened coordinates lies within a few
    posterior sds of the mode.

    Returns
    -------
    dict of numpy.ndarray
        Constrained values of ``mu`` and ``sigma`` (or ``m`` and ``kappa``), ``eta_nu`` and
        ``eta_tau`` (η free), ``pop_action_bias`` and ``action_bias_sigma`` (with a bias).
    """
    group = np.asarray(group)
    G = int(group.max()) + 1
    loc = laplace.loc

    def mean_sd(name: str) -> tuple[np.ndarray, np.ndarray]:  # per group (G, d), pooled (d,)
        a, b = blocks[name]
        means = np.stack([loc[group == g, a:b].mean(axis=0) for g in range(G)])
        resid = loc[:, a:b] - means[group]
        sd = np.sqrt(np.maximum((resid**2).sum(axis=0) / max(len(loc) - G, 1), 0.0025))
        return means, sd

    N = blocks["weights"][1] + 1
    V = zero_sum_basis(N)
    y_mean, _ = mean_sd("weights")
    out = {}
    if population == "logistic-normal":
        out["mu"] = y_mean @ V.T
        clr = loc[:, : N - 1] @ V.T
        clr_means = np.stack([clr[group == g].mean(axis=0) for g in range(G)])
        sd = np.sqrt(((clr - clr_means[group]) ** 2).sum(axis=0) / max(len(loc) - G, 1))
        out["sigma"] = np.tile(np.clip(sd, 0.05, 3.0), (G, 1))
    else:
        e = np.exp(y_mean @ V.T)
        out["m"] = e / e.sum(axis=1, keepdims=True)
        out["kappa"] = np.full(G, 20.0)
    if "eta" in blocks:
        m, sd = mean_sd("eta")
        out["eta_nu"] = m[:, 0]
        out["eta_tau"] = np.asarray(float(np.clip(sd[0], 0.05, 2.0)))
    if "bias" in blocks:
        m, sd = mean_sd("bias")
        A = m.shape[1] + 1
        out["pop_action_bias"] = m @ zero_sum_basis(A).T
        out["action_bias_sigma"] = np.full(G, float(np.clip(sd.mean(), 0.05, 2.0)))
    return {k: np.asarray(v, np.float32) for k, v in out.items()}


def initial_subject_values(
    laplace: Laplace,
    group: np.ndarray,
    blocks: dict[str, tuple[int, int]],
    noncentred: tuple[str, ...],
    population: Population,
) -> dict[str, np.ndarray]:
    """The subjects' coordinates at their Laplace modes, for a variational guide's start.

    The centred coordinates ``subject_v`` are 0 there (the whitening is centred on the
    modes); a non-centred block's ``<block>_xi`` is the mode standardised by the population
    start of :func:`initial_values` (the weights by the inverse of their Cholesky factor).

    Returns
    -------
    dict of numpy.ndarray
    """
    from bayes_modirl.inference.cohort import split_coordinates

    group = np.asarray(group)
    start = initial_values(laplace, group, blocks, population)
    noncentred, cen, _ = split_coordinates(blocks, tuple(noncentred), population)
    out: dict[str, np.ndarray] = {}
    if cen:
        out["subject_v"] = np.zeros((len(group), len(cen)), np.float32)
    for name in noncentred:
        a, b = blocks[name]
        x = laplace.loc[:, a:b]
        if name == "eta":
            xi = (x - start["eta_nu"][group, None]) / start["eta_tau"]
        elif name == "bias":
            V_A = zero_sum_basis(b - a + 1)
            xi = (x - (start["pop_action_bias"] @ V_A)[group]) / start["action_bias_sigma"][
                group, None
            ]
        else:
            V = zero_sum_basis(b - a + 1)
            L = np.asarray(logistic_normal_scale(jnp.asarray(start["sigma"])), float)
            xi = np.stack(
                [np.linalg.solve(L[g], x[s] - start["mu"][g] @ V) for s, g in enumerate(group)]
            )
        out[f"{name}_xi"] = np.asarray(xi, np.float32)
    return out


def subject_gamma_features(
    codes: ArrayLike, knots: ArrayLike, coefficients: ArrayLike, gamma: ArrayLike
) -> jax.Array:
    """Unit Q-values of every subject's module states at the subject's own γ.

    Parameters
    ----------
    codes : array_like, shape (N, A, S, R)
        Module state indices (as numbers, constant over the action axis), rows last.
    knots, coefficients : array_like
        Knots (G,) and spline coefficients (N, G − 1, 4, S_max, A).
    gamma : array_like, shape (S, N)
        Discount factors per subject and module.

    Returns
    -------
    jax.Array, shape (N, A, S, R)
    """
    from bayes_modirl.inference.model import gamma_features

    return jax.vmap(
        lambda c, g: gamma_features(c, (knots, coefficients), g, rows_last=True),
        in_axes=(2, 0),
        out_axes=2,
    )(jnp.asarray(codes), jnp.asarray(gamma))


# ---------------------------------------------------------------------------------------
# sampling and output


@dataclasses.dataclass(frozen=True)
class CohortDesign:
    """Who is who in a cohort: groups, trials and the labels of the coordinates.

    Attributes
    ----------
    group : numpy.ndarray of int, shape (S,), optional
        Group index of each subject (default: one group).
    trial : numpy.ndarray of int, shape (S, T), optional
        Index of each step's trial in ``trials`` (for the log-likelihood grouped by trial);
        default: one trial per subject.
    subjects, groups, trials, modules : sequences of str, optional
        Labels of the coordinates (default: ``S01``…, ``G1``…, the subjects, ``m0``…).
    """

    group: np.ndarray | None = None
    trial: np.ndarray | None = None
    subjects: Sequence[str] | None = None
    groups: Sequence[str] | None = None
    trials: Sequence[str] | None = None
    modules: Sequence[str] | None = None


@dataclasses.dataclass(frozen=True)
class CohortModel:
    """The hierarchical model's options.

    Attributes
    ----------
    eta : float, optional
        Fixed inverse temperature (default: subject values are inferred).
    population : {"logistic-normal", "dirichlet"}
        Population model of the weights.
    action_bias : bool
        Subject action biases around a population bias per group (see the module docstring).
    noncentred : sequence of str, optional
        Blocks of the subjects' coordinates to sample non-centred (``"weights"``, ``"eta"``,
        ``"bias"``); default: chosen from the data by
        :func:`~bayes_modirl.inference.cohort.choose_centring` (recorded in the attribute
        ``noncentred``).
    """

    eta: float | None = None
    population: Population = "logistic-normal"
    action_bias: bool = False
    noncentred: Sequence[str] | None = None

    def __post_init__(self) -> None:
        if self.population not in POPULATIONS:
            raise ValueError(f"population must be one of {POPULATIONS}, got {self.population!r}")


COHORT_NUTS = NutsSettings(warmup=500, draws=500, chains=4, target_accept=0.95)
"""The hierarchical fit's default sampler settings. 4 × (500 + 500) reaches a bulk and tail
ESS of at least 400 for every population parameter on the benchmark cohorts (10 and 50
subjects × 1,200 steps, η free, action bias on: smallest ESS 692 bulk and 781 tail, R-hat
at most 1.005; docs/performance.md), in two thirds of the time of 4 × (1000 + 1000). The
target acceptance is higher than NumPyro's default 0.8: on the bundled example study 0.8
and 0.9 left a divergent transition after warm-up and 0.95 none, at 10 % more leapfrog
steps."""


def cohort_arguments(options: dict[str, Any]) -> dict[str, Any]:
    """The settings of :func:`run_hierarchical` from flat keyword options, as ``fit`` takes
    them (``draws``, ``warmup``, ``chains``, ``target_accept``, ``method``, ``vi_steps``,
    ``vi_guide``, ``workers``, ``progress``); any other option is an error."""
    options = dict(options)
    names = ("draws", "warmup", "chains", "target_accept")
    sampler = dataclasses.replace(COHORT_NUTS, **{k: options.pop(k) for k in names if k in options})
    method = options.pop("method", "nuts")
    vi_options = {k: options.pop(f"vi_{k}") for k in ("steps", "guide") if f"vi_{k}" in options}
    if method not in ("nuts", "vi"):
        raise InputError(f"hierarchical fits use nuts or vi, not {method!r}")
    run = {"workers": options.pop("workers", None), "progress": bool(options.pop("progress", 0))}
    if options:
        raise InputError(f"a hierarchical fit has no option {sorted(options)[0]!r}")
    vi = ViSettings(**vi_options) if method == "vi" else None
    return {"sampler": sampler, "vi": vi, **run}


def run_hierarchical(
    F: np.ndarray | None,
    actions: np.ndarray,
    mask: np.ndarray,
    *,
    design: CohortDesign | None = None,
    model: CohortModel | None = None,
    sampler: NutsSettings = COHORT_NUTS,
    vi: ViSettings | None = None,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
    gamma: tuple[GammaSplines, np.ndarray] | None = None,
) -> xr.DataTree:
    """Sample a hierarchical model with NUTS (or VI) and return an ArviZ DataTree.

    On a multi-core CPU the chains run in parallel worker processes
    (:func:`~bayes_modirl.inference.chains.sample_chains`); the draws are the same for any
    number of workers. The fit runs in stages: the cohort's arrays
    (:func:`_cohort_inputs`), the sampler's start from each subject's Laplace approximation
    (:func:`_sampler_start`), the draws (:func:`cohort_draws`), and the DataTree
    (:func:`_cohort_datatree`).

    Parameters
    ----------
    F : numpy.ndarray, shape (S, T, N, A), or None
        Padded unit Q-values per subject; ``None`` with ``gamma`` (then its states give the
        data).
    actions : numpy.ndarray of int, shape (S, T)
    mask : numpy.ndarray of bool, shape (S, T)
        False on padding.
    design : CohortDesign, optional
        Groups, trials and labels (default: one group, one trial per subject).
    model : CohortModel, optional
        η fixed or free, the population model, the action bias, the centring.
    sampler : NutsSettings, default :data:`COHORT_NUTS`
        Warm-up, draws, chains and target acceptance of NUTS.
    vi : ViSettings, optional
        Fit by variational inference instead (:func:`~bayes_modirl.inference.vi.sample_vi`
        on the same whitened coordinates, ``chains × draws`` independent draws of
        ``sampler``), checked against the exact posterior by PSIS (attribute ``psis_khat``;
        above 0.7 the draws are not to be trusted). Fast for screening very large cohorts;
        NUTS is the reference.
    seed : int
    workers : int, optional
        Worker processes for the chains (default: one per chain up to the CPU cores, for
        fits of at least ``PARALLEL_MIN_WORK`` steps × chains × iterations; 0 runs them one
        after another in this process).
    progress : bool
        A progress bar over all chains.
    gamma : (GammaSplines, numpy.ndarray of int, shape (S, T, N)), optional
        Q-tables as splines in γ
        (:class:`~bayes_modirl.inference.gamma_splines.GammaSplines`, built by the world
        layer's ``gamma_qtables``) and the module state indices of every subject and
        (padded) step: every subject's γ per module is inferred around a population γ per
        group, on the grid's range (see the module docstring).

    Returns
    -------
    xarray.DataTree
        ``posterior``: ``w`` (subject, module), ``eta`` (subject), ``pop_w`` (group, module),
        ``pop_eta`` (group), ``w_diff`` (contrast, module), with ``action_bias`` also
        ``action_bias`` (subject, action), ``pop_action_bias`` (group, action) and
        ``action_bias_sigma`` (group), with ``gamma`` ``gamma`` (subject, module),
        ``pop_gamma`` (group, module) and ``gamma_spread`` (group, module), and the
        population parameters;
        ``sample_stats``: :data:`~bayes_modirl.inference.nuts_core.STATS`;
        ``log_likelihood``: ``action_by_trial`` (the log-likelihood of each trial's actions,
        for leave-one-trial-out LOO);
        ``observed_data``: ``action`` (subject, step); ``constant_data``: ``mask``,
        ``group``; ``predictive_mean``: ``action_prob`` (subject, step, action), the
        posterior-mean probability of every action at every step (zero on padding; for
        :mod:`~bayes_modirl.inference.fit_quality`); the configuration in the root
        attributes.
    """
    model = model or CohortModel()
    cohort = _cohort_inputs(F, actions, mask, design or CohortDesign(), gamma)
    start = _sampler_start(cohort, model)
    if (
        workers is None
        and int(np.sum(mask)) * sampler.chains * (sampler.warmup + sampler.draws)
        < PARALLEL_MIN_WORK
    ):
        workers = 0  # starting worker processes (seconds each) would cost more than it saves
    samples, stats, run_attrs = cohort_draws(start, sampler, vi, seed, workers, progress)
    return _cohort_datatree(cohort, model, start, samples, stats, {"seed": seed, **run_attrs})


@dataclasses.dataclass(frozen=True)
class _Cohort:
    """A cohort's arrays and labels, checked (the first stage of :func:`run_hierarchical`)."""

    F: np.ndarray  # (S, T, N, A); with gamma, the state indices repeated over actions
    actions: np.ndarray  # (S, T), 0 on padding
    mask: np.ndarray  # (S, T)
    group: np.ndarray  # (S,)
    trial: np.ndarray  # (S, T)
    subjects: list[str]
    groups: list[str]
    trials: list[str]
    modules: list[str]
    gamma_tables: GammaSplines | None
    states: np.ndarray | None  # (S, T, N)
    gamma_args: tuple | None  # knots, coefficients, low, high (None without γ)


def _cohort_inputs(
    F: np.ndarray | None,
    actions: np.ndarray,
    mask: np.ndarray,
    design: CohortDesign,
    gamma: tuple[GammaSplines, np.ndarray] | None,
) -> _Cohort:
    """Check the cohort's arrays and fill in the design's defaults."""
    gamma_tables, states = (None, None) if gamma is None else gamma
    gamma_args = None
    if gamma_tables is not None:
        if F is not None or states is None:
            raise InputError("with free gamma give the module states (states=), not F")
        states = np.asarray(states)
        if states.ndim != 3 or states.shape[:2] != np.shape(mask):
            raise InputError(f"states must have shape (S, T, N), got {states.shape}")
        F = np.repeat(states[..., None], gamma_tables.n_actions, axis=-1)
        knots, coefficients = gamma_tables.spline_arrays()
        gamma_args = (
            np.asarray(knots, np.float32),
            np.asarray(coefficients, np.float32),
            gamma_tables.low,
            gamma_tables.high,
        )
    F = np.asarray(F, dtype=np.float32)
    S, T, N, _ = F.shape
    d = design
    group = np.zeros(S, int) if d.group is None else np.asarray(d.group, int)
    G = int(group.max()) + 1
    subjects = list(d.subjects) if d.subjects is not None else [f"S{i + 1:02d}" for i in range(S)]
    trial, trials = d.trial, d.trials
    if trial is None:
        trial = np.repeat(np.arange(S)[:, None], T, axis=1)
        trials = subjects
    return _Cohort(
        F=F,
        actions=np.where(mask, actions, 0).astype(np.int32),
        mask=np.asarray(mask),
        group=group,
        trial=np.asarray(trial),
        subjects=subjects,
        groups=list(d.groups) if d.groups is not None else [f"G{g + 1}" for g in range(G)],
        trials=list(trials) if trials is not None else [str(i) for i in range(trial.max() + 1)],
        modules=list(d.modules) if d.modules is not None else [f"m{n}" for n in range(N)],
        gamma_tables=gamma_tables,
        states=states,
        gamma_args=gamma_args,
    )


@dataclasses.dataclass(frozen=True)
class SamplerStart:
    """The sampler's model, arguments and starting point (the second stage)."""

    model: Callable[..., None]  # hierarchical_model, or another over the same sites
    args: tuple  # its traced arguments
    kwargs: dict  # its static options
    n_subjects: int
    noncentred: tuple[str, ...]
    rows_per_subject: int
    init_values: dict[str, np.ndarray]
    subject_init_values: dict[str, np.ndarray]
    inverse_mass: dict[tuple[str, ...], np.ndarray]


def laplace_start(
    laplace: Laplace, group: np.ndarray, n_modules: int, n_actions: int, model: CohortModel
) -> tuple[tuple[str, ...], Whitening, dict[str, Any]]:
    """The sampler's coordinates and start from the subjects' Laplace approximations.

    Returns
    -------
    noncentred : tuple of str
        The blocks sampled non-centred (the model's, or chosen by
        :func:`~bayes_modirl.inference.cohort.choose_centring`).
    whitening : Whitening
        Of the centred coordinates (float32).
    start : dict
        ``init_values``, ``subject_init_values`` and ``inverse_mass`` (see
        :func:`initial_values`, :func:`initial_subject_values`,
        :func:`initial_inverse_mass`).
    """
    eta, bias = model.eta, bool(model.action_bias)
    blocks = subject_blocks(n_modules, n_actions, eta_free=eta is None, action_bias=bias)
    noncentred = model.noncentred
    if noncentred is None:
        noncentred = choose_centring(laplace, group, blocks)
    noncentred, cen, nonc = split_coordinates(blocks, tuple(noncentred), model.population)
    whitening = conditional_whitening(laplace, np.asarray(cen, int), np.asarray(nonc, int))
    start = {
        "init_values": initial_values(laplace, group, blocks, model.population),
        "subject_init_values": initial_subject_values(
            laplace, group, blocks, noncentred, model.population
        ),
        "inverse_mass": initial_inverse_mass(laplace, group, blocks, noncentred, model.population),
    }
    return (
        tuple(noncentred),
        Whitening(*(np.asarray(x, np.float32) for x in whitening)),
        start,
    )


def _sampler_start(c: _Cohort, model: CohortModel) -> SamplerStart:
    """Each subject's Laplace approximation: the whitening, centring and starting values."""
    N = c.F.shape[2]
    data = cohort_arrays(c.F, c.actions, c.mask)
    F_laplace = data.F
    if c.gamma_tables is not None:  # whitening from the features at the middle of the range
        mid = np.full(N, 0.5 * (c.gamma_tables.low + c.gamma_tables.high))
        table = np.asarray(c.gamma_tables.interpolate(mid))  # (N, S_max, A)
        codes = data.F[:, 0].astype(np.int64)  # (N, S, R)
        F_laplace = np.moveaxis(table[np.arange(N)[:, None, None], codes], -1, 1)
    eta, bias = model.eta, bool(model.action_bias)
    laplace = subject_laplace(F_laplace, data.counts, eta=eta, action_bias=bias)
    noncentred, whitening, start = laplace_start(laplace, c.group, N, data.F.shape[1], model)
    args = (
        data.F,
        data.counts,
        c.group,
        eta,
        whitening,
        None if c.gamma_tables is not None else chosen_features(data.F, data.counts),
        c.gamma_args,
    )
    kwargs = {
        "n_groups": len(c.groups),
        "population": model.population,
        "action_bias": bias,
        "noncentred": noncentred,
    }
    return SamplerStart(
        hierarchical_model, args, kwargs, len(c.group), noncentred, data.n_rows, **start
    )


def cohort_draws(
    start: SamplerStart,
    sampler: NutsSettings,
    vi: ViSettings | None,
    seed: int,
    workers: int | None,
    progress: bool,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict]:
    """The draws (each (chains, draws, ...)), their statistics and the run's attributes."""
    from bayes_modirl.inference.chains import sample_chains

    S = start.n_subjects
    if vi is not None:
        from bayes_modirl.inference.vi import sample_vi

        samples, info = sample_vi(
            start.model,
            start.args,
            start.kwargs,
            draws=sampler.draws * sampler.chains,
            steps=vi.steps,
            seed=seed,
            guide=vi.guide,
            progress=progress,
            init_values={**start.init_values, **start.subject_init_values},
        )
        # the PSIS weights of the draws against the exact posterior
        stats = {"log_weight": np.asarray(info["log_weights"])[None]}
        attrs = {
            "method": "vi-hierarchical",
            "draws": sampler.draws * sampler.chains,
            "warmup": 0,
            "chains": 1,
            "chain_method": "sequential",
            "psis_khat": float(info["khat"]),
            "vi_guide": info["guide"],
            "vi_steps": int(info["steps"]),
            "vi_final_loss": float(np.asarray(info["elbo"])[-1]),
        }
        return samples, stats, attrs
    samples, extra, n_workers = sample_chains(
        start.model,
        start.args,
        start.kwargs,
        settings=sampler,
        seed=seed,
        workers=workers,
        progress=progress,
        desc=f"NUTS, {S} subjects",
        inverse_mass_matrix=start.inverse_mass,
        init_values=start.init_values,
    )
    attrs = {
        "method": "nuts-hierarchical",
        "draws": sampler.draws,
        "warmup": sampler.warmup,
        "chains": sampler.chains,
        "chain_method": f"{n_workers} worker processes" if n_workers else "sequential",
        "target_accept": sampler.target_accept,
    }
    return samples, {k: np.asarray(v) for k, v in extra.items()}, attrs


_KEEP_SITES: dict[str, list[str]] = {
    "w": ["subject", "module"],
    "eta": ["subject"],
    "pop_w": ["group", "module"],
    "pop_eta": ["group"],
    "w_diff": ["contrast", "module"],
    "mu": ["group", "module"],
    "sigma": ["group", "module"],
    "m": ["group", "module"],
    "kappa": ["group"],
    "eta_tau": [],
    "action_bias": ["subject", "action"],
    "pop_action_bias": ["group", "action"],
    "action_bias_sigma": ["group"],
    "gamma": ["subject", "module"],
    "pop_gamma": ["group", "module"],
    "gamma_spread": ["group", "module"],
}
"""The posterior's sites and their dimensions (after chain and draw)."""


def posterior_labels(
    samples: dict[str, np.ndarray],
    subjects: Sequence[str],
    groups: Sequence[str],
    modules: Sequence[str],
    n_actions: int,
    model: CohortModel,
) -> tuple[dict[str, np.ndarray], dict[str, list[str]], dict[str, Any]]:
    """The posterior sites a cohort's DataTree keeps, with their dimensions and
    coordinates (subjects, modules, groups, the contrasts of each group against the first,
    the actions with a bias; ``group`` (subject) for the constant data).

    Returns
    -------
    posterior, dims, coords
    """
    post = {k: np.asarray(v) for k, v in samples.items() if k in _KEEP_SITES}
    dims = {k: v for k, v in _KEEP_SITES.items() if v} | {"group": ["subject"]}
    coords: dict[str, Any] = {
        "subject": list(subjects),
        "module": list(modules),
        "group": list(groups),
    }
    if model.action_bias:
        coords["action"] = np.arange(n_actions)
    if len(groups) > 1:
        coords["contrast"] = [f"{g} - {groups[0]}" for g in groups[1:]]
    return post, dims, coords


def _cohort_datatree(
    c: _Cohort,
    model: CohortModel,
    start: SamplerStart,
    samples: dict[str, np.ndarray],
    stats: dict[str, np.ndarray],
    run_attrs: dict,
) -> xr.DataTree:
    """The fit's DataTree (the last stage; see :func:`run_hierarchical`)."""
    from bayes_modirl.inference._datatree import fit_attrs

    T, A = c.F.shape[1], c.F.shape[3]
    per_trial, action_prob = _log_likelihood_by_trial(
        samples, c.F, c.actions, c.mask, model.eta, c.trial, len(c.trials),
        gamma_tables=c.gamma_tables,
    )  # fmt: skip
    post, dims, coords = posterior_labels(samples, c.subjects, c.groups, c.modules, A, model)
    dims |= {
        "action_by_trial": ["trial"],
        "action": ["subject", "step"],
        "mask": ["subject", "step"],
    }
    coords |= {"trial": c.trials, "step": np.arange(T)}
    gamma_attrs = (
        {}
        if c.gamma_tables is None
        else free_gamma_attrs(c.gamma_tables, c.gamma_tables.low, c.gamma_tables.high)
    )
    run_attrs = dict(run_attrs)
    attrs = fit_attrs(
        run_attrs.pop("method"),
        tuple(c.modules),
        population=model.population,
        eta=model.eta,
        action_bias=bool(model.action_bias),
        noncentred=",".join(start.noncentred) or "none",
        rows_per_subject=start.rows_per_subject,
        **run_attrs,
        **gamma_attrs,
    )
    data = {
        "posterior": post,
        "sample_stats": stats,
        "log_likelihood": {"action_by_trial": per_trial},
        "observed_data": {"action": np.where(c.mask, c.actions, -1)},
        "constant_data": {"mask": c.mask, "group": c.group},
    }
    if c.gamma_tables is not None:
        dims["states"] = ["subject", "step", "module"]
        data["constant_data"]["states"] = c.states
    tree = from_dict(data, coords=coords, dims=dims, attrs={"/": attrs})
    tree["predictive_mean"] = xr.Dataset(
        {"action_prob": (("subject", "step", "action"), action_prob)},
        coords={k: coords[k] for k in ("subject", "step")},
    )
    return tree


def _log_likelihood_by_trial(
    samples: dict[str, np.ndarray],
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    eta: float | None,
    trial: np.ndarray,
    n_trials: int,
    gamma_tables: GammaSplines | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Log-likelihood of each trial under each draw, and the mean action probabilities.

    Returns the log-likelihood of shape (C, D, n_trials) and the posterior mean over all
    draws of every action's probability at every step, shape (S, T, A) (for
    :mod:`~bayes_modirl.inference.fit_quality`; zero on padding).

    Computed from the draws' deterministic subject weights ``w`` (and ``eta``, the bias), in
    chunks of draws so that the pointwise (S, T, A) values of all draws never sit in memory
    at once: one compiled JAX function per chunk (float32, per-step log-softmax), which for
    200 subjects × 1,200 steps × 2,000 draws takes seconds where NumPy's einsum took
    minutes. With ``gamma_tables`` ``F`` holds state codes and every draw's features come
    from its own subject γ (``samples["gamma"]``), in NumPy.
    """
    mask = np.asarray(mask)
    w_all = np.asarray(samples["w"], np.float64)
    C, D, S, _ = w_all.shape
    eta_all = np.asarray(samples["eta"]) if eta is None else np.full(w_all.shape[:3], eta)
    beta_all = w_all * eta_all[..., None]  # (C, D, S, N)
    A = F.shape[-1]
    bias_all = samples.get("action_bias")  # (C, D, S, A) or None
    if bias_all is None:
        bias_all = np.zeros((C, D, S, A))
    trial_flat = np.where(mask, trial, n_trials).ravel()  # padding to an extra segment
    if gamma_tables is not None:
        return _log_likelihood_by_trial_gamma(
            samples, F, actions, mask, beta_all, bias_all, trial_flat, n_trials, gamma_tables
        )
    prob_sum = np.zeros((*F.shape[:2], A))
    chunk = max(1, min(64, int(2e7 // max(mask.size * A, 1))))
    flat_beta = beta_all.reshape(C * D, S, -1)
    flat_bias = bias_all.reshape(C * D, S, A)
    args = (
        jnp.asarray(F, jnp.float32),
        jnp.asarray(actions, jnp.int32),
        jnp.asarray(mask),
        jnp.asarray(trial_flat, jnp.int32),
    )
    flat_out = np.zeros((C * D, n_trials))
    for start in range(0, C * D, chunk):
        n = min(chunk, C * D - start)
        beta = np.zeros((chunk, *flat_beta.shape[1:]), np.float32)
        bias = np.zeros((chunk, S, A), np.float32)
        beta[:n], bias[:n] = flat_beta[start : start + n], flat_bias[start : start + n]
        ll, prob = _trial_chunk(jnp.asarray(beta), jnp.asarray(bias), *args, n_trials + 1, n)
        flat_out[start : start + n] = np.asarray(ll)[:n, :n_trials]
        prob_sum += np.asarray(prob, np.float64)
    return flat_out.reshape(C, D, n_trials), np.where(mask[..., None], prob_sum / (C * D), 0.0)


@partial(jax.jit, static_argnums=(6,))
def _trial_chunk(
    beta: jax.Array,
    bias: jax.Array,
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    trial_flat: jax.Array,
    n_segments: int,
    n_real: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Per-trial log-likelihood (d, n_segments) and summed action probabilities (S, T, A) of
    a chunk of d draws (the first ``n_real`` of which are real)."""
    logits = jnp.einsum("stna,dsn->dsta", F, beta) + bias[:, :, None, :]
    logp = jax.nn.log_softmax(logits, axis=-1)
    real = (jnp.arange(beta.shape[0]) < n_real)[:, None, None, None]
    prob = jnp.sum(jnp.where(real, jnp.exp(logp), 0.0), axis=0)
    chosen = jnp.take_along_axis(logp, actions[None, :, :, None], axis=-1)[..., 0]
    chosen = jnp.where(mask[None], chosen, 0.0).reshape(beta.shape[0], -1)
    ll = jax.vmap(lambda c: jax.ops.segment_sum(c, trial_flat, num_segments=n_segments))(chosen)
    return ll, prob


def _log_likelihood_by_trial_gamma(
    samples, F, actions, mask, beta_all, bias_all, trial_flat, n_trials, gamma_tables
):
    """:func:`_log_likelihood_by_trial` of a free-γ fit, in NumPy (features per draw)."""
    from scipy.special import log_softmax

    C, D = beta_all.shape[:2]
    gamma_all = np.asarray(samples["gamma"], np.float64)
    chunk = max(1, min(50, int(2e7 // max(F.size, 1))))
    chosen_idx = np.asarray(actions)[..., None]
    out = np.zeros((C, D, n_trials))
    prob_sum = np.zeros(F.shape[:2] + F.shape[3:])
    for c in range(C):
        for start in range(0, D, chunk):
            sl = slice(start, start + chunk)
            F_d = _features_per_draw(F, gamma_tables, gamma_all[c, sl])
            logits = np.einsum("dstna,dsn->dsta", F_d, beta_all[c, sl])
            logits = logits + np.asarray(bias_all[c, sl], np.float64)[:, :, None, :]
            logp = log_softmax(logits, axis=-1)
            prob_sum += np.exp(logp).sum(axis=0)
            ll = np.take_along_axis(logp, chosen_idx[None], axis=-1)[..., 0]  # (d, S, T)
            ll = np.where(mask[None], ll, 0.0).reshape(ll.shape[0], -1)
            for i, row in enumerate(ll):
                out[c, start + i] = np.bincount(trial_flat, row, minlength=n_trials + 1)[:n_trials]
    return out, np.where(mask[..., None], prob_sum / (C * D), 0.0)


def _features_per_draw(codes: np.ndarray, tables: GammaSplines, gamma: np.ndarray) -> np.ndarray:
    """Features (d, S, T, N, A) of state codes (S, T, N, A) at every draw's subject γ (d, S, N)."""
    states = np.asarray(codes)[..., 0].astype(np.int64)  # (S, T, N)
    modules = np.arange(states.shape[-1])[None, :]
    out = np.empty(gamma.shape[:1] + np.shape(codes))
    for d, draw in enumerate(gamma):
        for s, (g, st) in enumerate(zip(draw, states, strict=True)):
            out[d, s] = tables.interpolate(g)[modules, st]
    return out


def _gamma_attrs(dt: xr.DataTree) -> dict[str, float]:
    """The range of a free γ, for the views' summaries (empty when γ was fixed)."""
    return {k: float(dt.attrs[k]) for k in ("gamma_low", "gamma_high") if k in dt.attrs}


def _view_posterior(dt: xr.DataTree, post: xr.Dataset, prefix: str) -> dict[str, xr.DataArray]:
    """One subject's (``prefix=""``) or one group's (``prefix="pop_"``) posterior variables,
    named as in a single-subject fit: ``w``, ``action_bias`` and ``gamma`` when fitted,
    ``eta`` when free, and ``beta = w * eta`` (with the fit's fixed η when not free)."""
    out = {"w": post[f"{prefix}w"]}
    for name in ("action_bias", "gamma"):
        if prefix + name in post:
            out[name] = post[prefix + name]
    if f"{prefix}eta" in post:
        out["eta"] = post[f"{prefix}eta"]
        out["beta"] = out["w"] * out["eta"]
    else:
        out["beta"] = out["w"] * float(dt.attrs["eta"])
    return out


def _view(
    dt: xr.DataTree,
    posterior: dict[str, xr.DataArray],
    dim: str,
    groups: dict[str, xr.Dataset],
) -> xr.DataTree:
    """A view shaped like a single-subject fit: ``posterior`` (the variables of
    :func:`_view_posterior`, without the coordinate ``dim`` that picked them), the fit's
    ``sample_stats``, then ``groups``; with the range of a free γ in its attributes."""
    view = xr.DataTree.from_dict(
        {
            "posterior": xr.Dataset(posterior).drop_vars(dim, errors="ignore"),
            "sample_stats": dt["sample_stats"].dataset,
            **groups,
        }
    )
    view.attrs.update(_gamma_attrs(dt))
    if "likelihood" in dt.attrs:  # a sparse cohort's, whose summaries say what it cannot fix
        view.attrs["likelihood"] = dt.attrs["likelihood"]
    return view


def subject_view(dt: xr.DataTree, subject: str) -> xr.DataTree:
    """One subject of a hierarchical fit, shaped like a single-subject fit.

    The result has ``posterior`` (``w``, ``eta`` when free, ``beta``), the fit's
    ``sample_stats``, the subject's ``observed_data`` and ``predictive_mean``, so that
    :func:`~bayes_modirl.inference.summary.summarize` applies.
    """
    out = _view_posterior(dt, dt["posterior"].dataset.sel(subject=subject), "")
    if "observed_data" not in dt.children:  # a sparse cohort: the walker's model steps
        n = int(dt["constant_data"].dataset["model_steps"].sel(subject=subject))
        return _view(dt, out, "subject", {"observed_data": _no_actions(n)})
    obs = dt["observed_data"].dataset.sel(subject=subject)
    mask = dt["constant_data"].dataset["mask"].sel(subject=subject).values
    groups = {"observed_data": xr.Dataset({"action": ("step", obs["action"].values[mask])})}
    if "predictive_mean" in dt.children:  # absent from fits saved before it was added
        prob = dt["predictive_mean"].dataset["action_prob"].sel(subject=subject).values[mask]
        groups["predictive_mean"] = xr.Dataset({"action_prob": (("step", "action"), prob)})
    view = _view(dt, out, "subject", groups)
    if "heldout_by_subject" in dt.attrs:  # dense cohorts: each subject's held-out quality
        view.attrs["heldout"] = json.dumps(json.loads(dt.attrs["heldout_by_subject"])[subject])
    return view


def population_view(dt: xr.DataTree, group: str) -> xr.DataTree:
    """A group's population weights (and η), shaped like a single-subject posterior."""
    out = _view_posterior(dt, dt["posterior"].dataset.sel(group=group), "pop_")
    data = dt["constant_data"].dataset
    in_group = data["group"].values == list(dt["posterior"].dataset["group"].values).index(group)
    steps = data["model_steps"].values if "mask" not in data else data["mask"].values.sum(axis=1)
    n = int(steps[in_group].sum())
    return _view(dt, out, "group", {"observed_data": _no_actions(n)})


def cohort_views(dt: xr.DataTree) -> dict[Any, xr.DataTree]:
    """Every subject's view (:func:`subject_view`) and every group's population
    (:func:`population_view`), keyed as a study fit names its entries: the subject, then
    ``"population"`` (one group) or ``"population:<group>"``."""
    post = dt["posterior"].dataset
    groups = [str(g) for g in post["group"].values]
    views = {s: subject_view(dt, s) for s in post["subject"].values.tolist()}
    for g in groups:
        views["population" if len(groups) == 1 else f"population:{g}"] = population_view(dt, g)
    return views


def _no_actions(n: int) -> xr.Dataset:
    """``n`` steps' placeholder actions (a view's step count, for its summary)."""
    return xr.Dataset({"action": ("step", np.zeros(n, np.int8))})
