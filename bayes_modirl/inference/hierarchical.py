"""Hierarchical models over subjects (and groups of subjects).

Data of S subjects are padded to a common number of steps T and masked, so one compiled model
serves any cohort of that shape:

- ``F`` (S, T, N, A), ``actions`` (S, T), ``mask`` (S, T) bool;
- ``group`` (S,) int in ``[0, G)``: each group has its own population.

Two population models of the weights are offered.

``"logistic-normal"`` (default, non-centred)
    ``μ_g ~ ZeroSumNormal(1)`` (N,), ``σ_g ~ HalfNormal(1)`` (N,),
    ``z_s ~ ZeroSumNormal(1)`` (N,), ``w_s = softmax(μ_{g(s)} + σ_{g(s)} ⊙ z_s)``. The
    population weights reported are ``softmax(μ_g)``, the weights of the group's median
    subject. Softmax ignores a constant added to all logits; the zero-sum constraints remove
    that direction from μ and z, which keeps NUTS's trees short.

``"dirichlet"``
    ``m_g ~ Dirichlet(1)``, ``κ_g ~ LogNormal(log 20, 1)``, ``w_s ~ Dirichlet(κ_g m_g)``;
    ``m_g`` are the population weights (the group's mean subject).

Inverse temperatures: fixed (one number for everyone) or ``log η_s = ν_{g(s)} + τ ξ_s`` with
``ν_g ~ Normal(log 10, 1.5)`` (the prior of the single-subject model on the log scale),
``τ ~ HalfNormal(0.5)``, ``ξ_s ~ Normal(0, 1)``; the population value is ``exp(ν_g)``.

Intrinsic action preferences (``action_bias=True``): a zero-sum bias per action added to the
logits, per subject around its group's, non-centred: ``β_g ~ ZeroSumNormal(1)`` (A,) (the
single-subject prior, :data:`~bayes_modirl.inference.model.ACTION_BIAS_SCALE`),
``ς_g ~ HalfNormal(0.5)``, ``ζ_s ~ ZeroSumNormal(1)`` (A,), ``b_s = β_{g(s)} + ς_{g(s)} ζ_s``
(zero-sum, like both terms); the population value is ``β_g`` (``pop_action_bias``).

Discount factors (``gamma_knots`` and ``gamma_coefficients`` given, the splines of
:class:`~bayes_modirl.world.qgamma.GammaQTables`; ``F`` then holds module state indices):
every subject has its own γ per module, around its group's on the logit scale of γ's range
``[low, high]``, non-centred: ``λ_g ~ Normal(0, 1.5)`` (N,), ``ω_g ~ HalfNormal(0.5)`` (N,),
``ε_s ~ Normal(0, 1)`` (N,), ``γ_s = low + (high − low) · sigmoid(λ_{g(s)} + ω_{g(s)} ⊙ ε_s)``.
Normal(0, 1.5) on the logit scale puts a nearly flat prior on the population γ across the
range (the single-subject prior is uniform), and a spread of 0.5 lets subjects' horizons
differ by a factor of a few. The population value is ``pop_gamma`` =
``low + (high − low) · sigmoid(λ_g)``, the γ of the group's median subject.

Deterministic sites: ``pop_w`` (G, N), ``pop_eta`` (G,) when η is free, ``gamma`` (S, N) and
``pop_gamma`` (G, N) with free γ, and ``w_diff`` (G − 1, N) = ``pop_w[g] − pop_w[0]`` (each
group against the first) when G > 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import xarray as xr
from arviz_base import from_dict
from jax.typing import ArrayLike

from bayes_modirl.errors import InputError
from bayes_modirl.inference.model import ACTION_BIAS_SCALE, ETA_PRIOR
from bayes_modirl.world.qgamma import GammaQTables

__all__ = [
    "POPULATIONS",
    "hierarchical_model",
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
    actions: ArrayLike | None,
    mask: ArrayLike,
    group: ArrayLike,
    eta: ArrayLike | None = None,
    gamma_knots: ArrayLike | None = None,
    gamma_coefficients: ArrayLike | None = None,
    gamma_low: ArrayLike = 0.5,
    gamma_high: ArrayLike = 0.99,
    *,
    n_groups: int = 1,
    population: Population = "logistic-normal",
    action_bias: bool = False,
) -> None:
    """NumPyro model of a cohort: subject weights drawn from group populations.

    Parameters
    ----------
    F : array_like, shape (S, T, N, A)
        Unit Q-values per subject and (padded) step; with free γ the module state indices
        (as numbers, constant over the action axis).
    actions : array_like of int, shape (S, T), optional
        Observed actions (``None`` to sample them).
    mask : array_like of bool, shape (S, T)
        ``False`` marks padding.
    group : array_like of int, shape (S,)
        Group index of each subject, in ``[0, n_groups)``.
    eta : float, optional
        Fixed inverse temperature of every subject; ``None`` infers subject values.
    gamma_knots, gamma_coefficients : array_like, optional
        Knots (G_knots,) and spline coefficients (N, G_knots − 1, 4, S_max, A) of the
        Q-tables as functions of γ (:meth:`~bayes_modirl.world.qgamma.GammaQTables.spline_arrays`):
        subject γ around a population γ per group (see the module docstring).
    gamma_low, gamma_high : float
        Range of a free γ.
    n_groups : int
        Number of groups G (static: it shapes the model).
    population : {"logistic-normal", "dirichlet"}
        Population model of the weights (see the module docstring).
    action_bias : bool, default False
        Add subject action biases around a population bias per group (static).

    Notes
    -----
    Sample sites: population parameters (``mu``, ``sigma``, ``z`` or ``m``, ``kappa``),
    ``w`` (S, N), ``eta_nu``, ``eta_tau``, ``eta_xi`` when η is free, ``pop_action_bias``
    (G, A), ``action_bias_sigma`` (G,), ``action_bias_z`` (S, A) with ``action_bias``;
    ``gamma_loc`` (G, N), ``gamma_spread`` (G, N), ``gamma_z`` (S, N) with free γ;
    deterministic ``eta`` (S,), ``pop_w``, ``pop_eta``, ``w_diff``, ``action_bias`` (S, A),
    ``gamma`` (S, N), ``pop_gamma`` (G, N).
    With ``actions`` given, their log-likelihood
    enters as the factor ``action``; with ``actions=None``, ``action`` (S, T) is sampled.
    """
    F = jnp.asarray(F)
    S, T, N, A = F.shape
    group = jnp.asarray(group)
    with numpyro.plate("group", n_groups, dim=-1):
        if population == "logistic-normal":
            mu = numpyro.sample("mu", dist.ZeroSumNormal(1.0, event_shape=(N,)))
            sigma = numpyro.sample("sigma", dist.HalfNormal(1.0).expand([N]).to_event(1))
            pop_w = jax.nn.softmax(mu, axis=-1)
        elif population == "dirichlet":
            m = numpyro.sample("m", dist.Dirichlet(jnp.ones(N)))
            kappa = numpyro.sample("kappa", dist.LogNormal(math.log(20.0), 1.0))
            pop_w = m
        else:
            raise ValueError(f"population must be one of {POPULATIONS}, got {population!r}")
        if eta is None:
            nu = numpyro.sample("eta_nu", dist.Normal(ETA_PRIOR[0], ETA_PRIOR[1]))
        if action_bias:
            pop_b = numpyro.sample(
                "pop_action_bias", dist.ZeroSumNormal(ACTION_BIAS_SCALE, event_shape=(A,))
            )
            b_sigma = numpyro.sample("action_bias_sigma", dist.HalfNormal(0.5))
        if gamma_knots is not None:
            g_loc = numpyro.sample("gamma_loc", dist.Normal(0.0, 1.5).expand([N]).to_event(1))
            g_spread = numpyro.sample("gamma_spread", dist.HalfNormal(0.5).expand([N]).to_event(1))
    numpyro.deterministic("pop_w", pop_w)
    if n_groups > 1:
        numpyro.deterministic("w_diff", pop_w[1:] - pop_w[:1])
    if eta is None:
        tau = numpyro.sample("eta_tau", dist.HalfNormal(0.5))
        numpyro.deterministic("pop_eta", jnp.exp(nu))
    with numpyro.plate("subject", S, dim=-1):
        if population == "logistic-normal":
            z = numpyro.sample("z", dist.ZeroSumNormal(1.0, event_shape=(N,)))
            w = numpyro.deterministic("w", jax.nn.softmax(mu[group] + sigma[group] * z, axis=-1))
        else:
            w = numpyro.sample("w", dist.Dirichlet(kappa[group, None] * m[group]))
        if eta is None:
            xi = numpyro.sample("eta_xi", dist.Normal(0.0, 1.0))
            eta_s = numpyro.deterministic("eta", jnp.exp(nu[group] + tau * xi))
        else:
            eta_s = jnp.broadcast_to(jnp.asarray(eta, F.dtype), (S,))
        if action_bias:
            zb = numpyro.sample("action_bias_z", dist.ZeroSumNormal(1.0, event_shape=(A,)))
            b_s = numpyro.deterministic("action_bias", pop_b[group] + b_sigma[group, None] * zb)
        if gamma_knots is not None:
            gz = numpyro.sample("gamma_z", dist.Normal(0.0, 1.0).expand([N]).to_event(1))
            width = jnp.asarray(gamma_high, F.dtype) - jnp.asarray(gamma_low, F.dtype)
            numpyro.deterministic("pop_gamma", gamma_low + width * jax.nn.sigmoid(g_loc))
            gamma_s = numpyro.deterministic(
                "gamma", gamma_low + width * jax.nn.sigmoid(g_loc[group] + g_spread[group] * gz)
            )
            F = subject_gamma_features(F, gamma_knots, gamma_coefficients, gamma_s)
    logits = action_logits(F, eta_s[:, None] * w)
    if action_bias:
        logits = logits + b_s[:, None, :]
    mask = jnp.asarray(mask)
    if actions is None:
        with (
            numpyro.plate("subject_obs", S, dim=-2),
            numpyro.plate("step", T, dim=-1),
            numpyro.handlers.mask(mask=mask),
        ):
            numpyro.sample("action", dist.Categorical(logits=logits))
    else:
        numpyro.factor("action", masked_log_likelihood(logits, jnp.asarray(actions), mask))


def subject_gamma_features(
    codes: ArrayLike, knots: ArrayLike, coefficients: ArrayLike, gamma: ArrayLike
) -> jax.Array:
    """Unit Q-values of every subject's module states at the subject's own γ.

    Parameters
    ----------
    codes : array_like, shape (S, T, N, A)
        Module state indices (as numbers, constant over the action axis).
    knots, coefficients : array_like
        Knots (G,) and spline coefficients (N, G − 1, 4, S_max, A).
    gamma : array_like, shape (S, N)
        Discount factors per subject and module.

    Returns
    -------
    jax.Array, shape (S, T, N, A)
    """
    from bayes_modirl.inference.model import gamma_features

    return jax.vmap(lambda c, g: gamma_features(c, (knots, coefficients), g, rows_last=False))(
        jnp.asarray(codes), jnp.asarray(gamma)
    )


def action_logits(F: ArrayLike, beta: ArrayLike) -> jax.Array:
    """Logits of the actions, ``Σ_n β_sn F[s, t, n, a]``.

    Written as N fused multiply-adds rather than an einsum: on CPU, XLA lowers the
    einsum to a batched dot with tiny inner dimensions, which is several times slower.

    Parameters
    ----------
    F : array_like, shape (S, T, N, A)
    beta : array_like, shape (S, N)
        Scaled weights ``η_s w_s``.

    Returns
    -------
    jax.Array, shape (S, T, A)
    """
    F = jnp.asarray(F)
    beta = jnp.asarray(beta)
    out = F[:, :, 0, :] * beta[:, 0, None, None]
    for n in range(1, F.shape[2]):
        out = out + F[:, :, n, :] * beta[:, n, None, None]
    return out


def masked_log_likelihood(logits: ArrayLike, actions: ArrayLike, mask: ArrayLike) -> jax.Array:
    """Summed log-probability of the chosen actions over unmasked steps.

    Each step's ``log softmax`` is formed before summing (not as ``Σ chosen logits −
    Σ logsumexp``, whose two large sums cancel catastrophically in float32).

    Parameters
    ----------
    logits : array_like, shape (S, T, A)
    actions : array_like of int, shape (S, T)
    mask : array_like of bool, shape (S, T)

    Returns
    -------
    jax.Array, shape ()
    """
    logits = jnp.asarray(logits)
    shifted = logits - jax.lax.stop_gradient(logits.max(-1, keepdims=True))
    chosen = jnp.take_along_axis(shifted, jnp.asarray(actions)[..., None], axis=-1)[..., 0]
    logp = chosen - jnp.log(jnp.sum(jnp.exp(shifted), axis=-1))
    return jnp.sum(jnp.where(mask, logp, 0.0))


# ---------------------------------------------------------------------------------------
# sampling and output


def run_hierarchical(
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    *,
    group: np.ndarray | None = None,
    trial: np.ndarray | None = None,
    eta: float | None = None,
    population: Population = "logistic-normal",
    action_bias: bool = False,
    subjects: Sequence[str] | None = None,
    groups: Sequence[str] | None = None,
    trials: Sequence[str] | None = None,
    modules: Sequence[str] | None = None,
    draws: int = 1000,
    warmup: int = 1000,
    chains: int = 4,
    seed: int = 0,
    target_accept: float = 0.95,
    workers: int | None = None,
    progress: bool = False,
    gamma_tables: GammaQTables | None = None,
    states: np.ndarray | None = None,
) -> xr.DataTree:
    """Sample a hierarchical model with NUTS and return an ArviZ DataTree.

    On a multi-core CPU the chains run in parallel worker processes
    (:func:`~bayes_modirl.inference.chains.sample_chains`); the draws are the same for any
    number of workers.

    Parameters
    ----------
    F : numpy.ndarray, shape (S, T, N, A), or None
        Padded unit Q-values per subject; ``None`` with ``gamma_tables`` (then ``states``
        give the data).
    actions : numpy.ndarray of int, shape (S, T)
    mask : numpy.ndarray of bool, shape (S, T)
        False on padding.
    group : numpy.ndarray of int, shape (S,), optional
        Group index of each subject (default: one group).
    trial : numpy.ndarray of int, shape (S, T), optional
        Index of each step's trial in ``trials`` (for the log-likelihood grouped by trial);
        default: one trial per subject.
    eta : float, optional
        Fixed inverse temperature (default: subject values are inferred).
    population : {"logistic-normal", "dirichlet"}
        Population model of the weights.
    action_bias : bool, default False
        Subject action biases around a population bias per group (see the module docstring).
    subjects, groups, trials, modules : sequences of str, optional
        Labels of the coordinates.
    draws, warmup, chains, seed, target_accept
        NUTS settings. The target acceptance is higher than NumPyro's default 0.8: on the
        bundled example study 0.8 and 0.9 left a divergent transition after warm-up and 0.95
        none, at 10 % more leapfrog steps.
    workers : int, optional
        Worker processes for the chains (default: one per chain up to the CPU cores, for
        fits of at least ``PARALLEL_MIN_WORK`` steps × chains × iterations; 0 runs them one
        after another in this process).
    progress : bool
        A progress bar over all chains.
    gamma_tables : GammaQTables, optional
        Q-tables as splines in γ (:func:`~bayes_modirl.world.qgamma.gamma_qtables`): every
        subject's γ per module is inferred around a population γ per group, on the grid's
        range (see the module docstring).
    states : numpy.ndarray of int, shape (S, T, N), optional
        Module state indices of every subject and (padded) step, with ``gamma_tables``.

    Returns
    -------
    xarray.DataTree
        ``posterior``: ``w`` (subject, module), ``eta`` (subject), ``pop_w`` (group, module),
        ``pop_eta`` (group), ``w_diff`` (contrast, module), with ``action_bias`` also
        ``action_bias`` (subject, action), ``pop_action_bias`` (group, action) and
        ``action_bias_sigma`` (group), with ``gamma_tables`` ``gamma`` (subject, module),
        ``pop_gamma`` (group, module) and ``gamma_spread`` (group, module), and the
        population parameters;
        ``sample_stats``: ``diverging``, ``n_steps``, ``acceptance_rate``, ``energy``;
        ``log_likelihood``: ``action_by_trial`` (the log-likelihood of each trial's actions,
        for leave-one-trial-out LOO);
        ``observed_data``: ``action`` (subject, step); ``constant_data``: ``mask``,
        ``group``; ``predictive_mean``: ``action_prob`` (subject, step, action), the
        posterior-mean probability of every action at every step (zero on padding; for
        :mod:`~bayes_modirl.inference.fit_quality`); the configuration in the root
        attributes.
    """
    from bayes_modirl.inference._datatree import fit_attrs
    from bayes_modirl.inference.chains import sample_chains

    gamma_args: tuple = (None, None, 0.5, 0.99)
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
    elif states is not None:
        raise InputError("states are the data of a free-gamma fit; give gamma_tables as well")
    F = np.asarray(F, dtype=np.float32)
    S, T, N, _ = F.shape
    actions = np.where(mask, actions, 0).astype(np.int32)
    group = np.zeros(S, int) if group is None else np.asarray(group, int)
    G = int(group.max()) + 1
    subjects = list(subjects) if subjects is not None else [f"S{i + 1:02d}" for i in range(S)]
    groups = list(groups) if groups is not None else [f"G{g + 1}" for g in range(G)]
    modules = list(modules) if modules is not None else [f"m{n}" for n in range(N)]
    if trial is None:
        trial = np.repeat(np.arange(S)[:, None], T, axis=1)
        trials = subjects
    trials = list(trials) if trials is not None else [str(i) for i in range(trial.max() + 1)]
    if population not in POPULATIONS:
        raise ValueError(f"population must be one of {POPULATIONS}, got {population!r}")

    args = (F, actions, np.asarray(mask), group, eta, *gamma_args)
    kwargs = {"n_groups": G, "population": population, "action_bias": bool(action_bias)}
    if workers is None and int(np.sum(mask)) * chains * (warmup + draws) < PARALLEL_MIN_WORK:
        workers = 0  # starting worker processes (seconds each) would cost more than it saves
    samples, extra, n_workers = sample_chains(
        hierarchical_model,
        args,
        kwargs,
        chains=chains,
        warmup=warmup,
        draws=draws,
        seed=seed,
        target_accept=target_accept,
        workers=workers,
        progress=progress,
        desc=f"NUTS, {S} subjects",
    )
    per_trial, action_prob = _log_likelihood_by_trial(
        samples, F, actions, mask, eta, trial, len(trials), gamma_tables=gamma_tables
    )
    keep_sites = (
        *("w", "eta", "pop_w", "pop_eta", "w_diff", "mu", "sigma", "m", "kappa", "eta_tau"),
        *("action_bias", "pop_action_bias", "action_bias_sigma"),
        *("gamma", "pop_gamma", "gamma_spread"),
    )
    post = {k: np.asarray(v) for k, v in samples.items() if k in keep_sites}
    contrasts = [f"{g} - {groups[0]}" for g in groups[1:]]
    dims = {
        "w": ["subject", "module"],
        "eta": ["subject"],
        "pop_w": ["group", "module"],
        "pop_eta": ["group"],
        "w_diff": ["contrast", "module"],
        "mu": ["group", "module"],
        "sigma": ["group", "module"],
        "m": ["group", "module"],
        "kappa": ["group"],
        "action_bias": ["subject", "action"],
        "pop_action_bias": ["group", "action"],
        "action_bias_sigma": ["group"],
        "gamma": ["subject", "module"],
        "pop_gamma": ["group", "module"],
        "gamma_spread": ["group", "module"],
        "action_by_trial": ["trial"],
        "action": ["subject", "step"],
        "mask": ["subject", "step"],
        "group": ["subject"],
    }
    coords = {
        "subject": subjects,
        "module": modules,
        "group": groups,
        "trial": trials,
        "step": np.arange(T),
    }
    if action_bias:
        coords["action"] = np.arange(F.shape[3])
    if contrasts:
        coords["contrast"] = contrasts
    stats = {
        "diverging": np.asarray(extra["diverging"]),
        "n_steps": np.asarray(extra["num_steps"]),
        "acceptance_rate": np.asarray(extra["accept_prob"]),
        "energy": np.asarray(extra["energy"]),
    }
    attrs = fit_attrs(
        "nuts-hierarchical",
        tuple(modules),
        population=population,
        eta=eta,
        action_bias=bool(action_bias),
        seed=seed,
        draws=draws,
        warmup=warmup,
        chains=chains,
        chain_method=f"{n_workers} worker processes" if n_workers else "sequential",
        target_accept=target_accept,
        **(
            {}
            if gamma_tables is None
            else {
                "gamma": "free",
                "gamma_low": gamma_tables.low,
                "gamma_high": gamma_tables.high,
                "gamma_grid": gamma_tables.gammas,
            }
        ),
    )
    data = {
        "posterior": post,
        "sample_stats": stats,
        "log_likelihood": {"action_by_trial": per_trial},
        "observed_data": {"action": np.where(mask, actions, -1)},
        "constant_data": {"mask": np.asarray(mask), "group": group},
    }
    if gamma_tables is not None:
        dims["states"] = ["subject", "step", "module"]
        data["constant_data"]["states"] = states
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
    chunk: int = 50,
    gamma_tables: GammaQTables | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Log-likelihood of each trial under each draw, and the mean action probabilities.

    Returns the log-likelihood of shape (C, D, n_trials) and the posterior mean over all
    draws of every action's probability at every step, shape (S, T, A) (for
    :mod:`~bayes_modirl.inference.fit_quality`; zero on padding).

    Computed in NumPy from the draws' deterministic subject weights ``w`` (and ``eta``), in
    chunks of draws so that the pointwise (S, T) values of all draws never sit in memory at
    once. (NumPy rather than JAX: after NumPyro's parallel chains, a new JAX compilation in
    the same process can take gigabytes on CPU.) With ``gamma_tables`` ``F`` holds state
    codes and every draw's features come from its own subject γ (``samples["gamma"]``).
    """
    from scipy.special import log_softmax

    F = np.asarray(F, np.float64)
    mask = np.asarray(mask)
    chosen = np.asarray(actions)[..., None]
    w_all = np.asarray(samples["w"], np.float64)
    C, D = w_all.shape[:2]
    eta_all = np.asarray(samples["eta"]) if eta is None else np.full(w_all.shape[:3], eta)
    bias_all = samples.get("action_bias")  # (C, D, S, A) or None
    gamma_all = None if gamma_tables is None else np.asarray(samples["gamma"], np.float64)
    if gamma_all is not None:  # per-draw features: fewer draws at a time
        chunk = max(1, min(chunk, int(2e7 // max(F.size, 1))))
    onehot = np.zeros((mask.size, n_trials))
    rows = np.flatnonzero(mask.ravel())
    onehot[rows, np.asarray(trial).ravel()[rows]] = 1.0
    out = np.zeros((C, D, n_trials))
    prob_sum = np.zeros(F.shape[:2] + F.shape[3:])
    for c in range(C):
        for start in range(0, D, chunk):
            sl = slice(start, start + chunk)
            if gamma_all is None:
                beta_F = np.einsum("stna,dsn->dsta", F, w_all[c, sl])
            else:
                F_d = _features_per_draw(F, gamma_tables, gamma_all[c, sl])
                beta_F = np.einsum("dstna,dsn->dsta", F_d, w_all[c, sl])
            logits = eta_all[c, sl][..., None, None] * beta_F
            if bias_all is not None:
                logits = logits + np.asarray(bias_all[c, sl], np.float64)[:, :, None, :]
            logp = log_softmax(logits, axis=-1)
            prob_sum += np.exp(logp).sum(axis=0)
            ll = np.take_along_axis(logp, chosen[None], axis=-1)[..., 0]  # (d, S, T)
            out[c, sl] = ll.reshape(ll.shape[0], -1) @ onehot
    return out, np.where(mask[..., None], prob_sum / (C * D), 0.0)


def _features_per_draw(codes: np.ndarray, tables: GammaQTables, gamma: np.ndarray) -> np.ndarray:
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


def subject_view(dt: xr.DataTree, subject: str) -> xr.DataTree:
    """One subject of a hierarchical fit, shaped like a single-subject fit.

    The result has ``posterior`` (``w``, ``eta`` when free, ``beta``), the fit's
    ``sample_stats``, the subject's ``observed_data`` and ``predictive_mean``, so that
    :func:`~bayes_modirl.inference.summary.summarize` applies.
    """
    post = dt["posterior"].dataset.sel(subject=subject)
    out = {"w": post["w"]}
    if "action_bias" in post:
        out["action_bias"] = post["action_bias"]
    if "gamma" in post:
        out["gamma"] = post["gamma"]
    if "eta" in post:
        out["eta"] = post["eta"]
        out["beta"] = post["w"] * post["eta"]
    else:
        eta = float(dt.attrs["eta"])
        out["beta"] = post["w"] * eta
    obs = dt["observed_data"].dataset.sel(subject=subject)
    mask = dt["constant_data"].dataset["mask"].sel(subject=subject).values
    observed = xr.Dataset({"action": ("step", obs["action"].values[mask])})
    groups = {
        "posterior": xr.Dataset(out).drop_vars("subject", errors="ignore"),
        "sample_stats": dt["sample_stats"].dataset,
        "observed_data": observed,
    }
    if "predictive_mean" in dt.children:  # absent from fits saved before it was added
        prob = dt["predictive_mean"].dataset["action_prob"].sel(subject=subject).values[mask]
        groups["predictive_mean"] = xr.Dataset({"action_prob": (("step", "action"), prob)})
    view = xr.DataTree.from_dict(groups)
    view.attrs.update(_gamma_attrs(dt))
    return view


def population_view(dt: xr.DataTree, group: str) -> xr.DataTree:
    """A group's population weights (and η), shaped like a single-subject posterior."""
    post = dt["posterior"].dataset.sel(group=group)
    out = {"w": post["pop_w"]}
    if "pop_action_bias" in post:
        out["action_bias"] = post["pop_action_bias"]
    if "pop_gamma" in post:
        out["gamma"] = post["pop_gamma"]
    if "pop_eta" in post:
        out["eta"] = post["pop_eta"]
        out["beta"] = post["pop_w"] * post["pop_eta"]
    else:
        out["beta"] = post["pop_w"] * float(dt.attrs["eta"])
    mask = dt["constant_data"].dataset["mask"]
    in_group = dt["constant_data"].dataset["group"].values == list(
        dt["posterior"].dataset["group"].values
    ).index(group)
    n = int(mask.values[in_group].sum())
    view = xr.DataTree.from_dict(
        {
            "posterior": xr.Dataset(out).drop_vars("group", errors="ignore"),
            "sample_stats": dt["sample_stats"].dataset,
            "observed_data": xr.Dataset({"action": ("step", np.zeros(n, np.int8))}),
        }
    )
    view.attrs.update(_gamma_attrs(dt))
    return view
