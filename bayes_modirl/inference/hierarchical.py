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

Deterministic sites: ``pop_w`` (G, N), ``pop_eta`` (G,) when η is free, and ``w_diff``
(G − 1, N) = ``pop_w[g] − pop_w[0]`` (each group against the first) when G > 1.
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

from bayes_modirl.inference.model import ACTION_BIAS_SCALE, ETA_PRIOR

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
    *,
    n_groups: int = 1,
    population: Population = "logistic-normal",
    action_bias: bool = False,
) -> None:
    """NumPyro model of a cohort: subject weights drawn from group populations.

    Parameters
    ----------
    F : array_like, shape (S, T, N, A)
        Unit Q-values per subject and (padded) step.
    actions : array_like of int, shape (S, T), optional
        Observed actions (``None`` to sample them).
    mask : array_like of bool, shape (S, T)
        ``False`` marks padding.
    group : array_like of int, shape (S,)
        Group index of each subject, in ``[0, n_groups)``.
    eta : float, optional
        Fixed inverse temperature of every subject; ``None`` infers subject values.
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
    deterministic ``eta`` (S,), ``pop_w``, ``pop_eta``, ``w_diff``, ``action_bias`` (S, A).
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
) -> xr.DataTree:
    """Sample a hierarchical model with NUTS and return an ArviZ DataTree.

    On a multi-core CPU the chains run in parallel worker processes
    (:func:`~bayes_modirl.inference.chains.sample_chains`); the draws are the same for any
    number of workers.

    Parameters
    ----------
    F : numpy.ndarray, shape (S, T, N, A)
        Padded unit Q-values per subject.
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

    Returns
    -------
    xarray.DataTree
        ``posterior``: ``w`` (subject, module), ``eta`` (subject), ``pop_w`` (group, module),
        ``pop_eta`` (group), ``w_diff`` (contrast, module), with ``action_bias`` also
        ``action_bias`` (subject, action), ``pop_action_bias`` (group, action) and
        ``action_bias_sigma`` (group), and the population parameters;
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

    args = (F, actions, np.asarray(mask), group, eta)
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
        samples, F, actions, mask, eta, trial, len(trials)
    )
    keep_sites = (
        *("w", "eta", "pop_w", "pop_eta", "w_diff", "mu", "sigma", "m", "kappa", "eta_tau"),
        *("action_bias", "pop_action_bias", "action_bias_sigma"),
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
    )
    data = {
        "posterior": post,
        "sample_stats": stats,
        "log_likelihood": {"action_by_trial": per_trial},
        "observed_data": {"action": np.where(mask, actions, -1)},
        "constant_data": {"mask": np.asarray(mask), "group": group},
    }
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
) -> tuple[np.ndarray, np.ndarray]:
    """Log-likelihood of each trial under each draw, and the mean action probabilities.

    Returns the log-likelihood of shape (C, D, n_trials) and the posterior mean over all
    draws of every action's probability at every step, shape (S, T, A) (for
    :mod:`~bayes_modirl.inference.fit_quality`; zero on padding).

    Computed in NumPy from the draws' deterministic subject weights ``w`` (and ``eta``), in
    chunks of draws so that the pointwise (S, T) values of all draws never sit in memory at
    once. (NumPy rather than JAX: after NumPyro's parallel chains, a new JAX compilation in
    the same process can take gigabytes on CPU.)
    """
    from scipy.special import log_softmax

    F = np.asarray(F, np.float64)
    mask = np.asarray(mask)
    chosen = np.asarray(actions)[..., None]
    w_all = np.asarray(samples["w"], np.float64)
    C, D = w_all.shape[:2]
    eta_all = np.asarray(samples["eta"]) if eta is None else np.full(w_all.shape[:3], eta)
    bias_all = samples.get("action_bias")  # (C, D, S, A) or None
    onehot = np.zeros((mask.size, n_trials))
    rows = np.flatnonzero(mask.ravel())
    onehot[rows, np.asarray(trial).ravel()[rows]] = 1.0
    out = np.zeros((C, D, n_trials))
    prob_sum = np.zeros(F.shape[:2] + F.shape[3:])
    for c in range(C):
        for start in range(0, D, chunk):
            sl = slice(start, start + chunk)
            logits = eta_all[c, sl][..., None, None] * np.einsum("stna,dsn->dsta", F, w_all[c, sl])
            if bias_all is not None:
                logits = logits + np.asarray(bias_all[c, sl], np.float64)[:, :, None, :]
            logp = log_softmax(logits, axis=-1)
            prob_sum += np.exp(logp).sum(axis=0)
            ll = np.take_along_axis(logp, chosen[None], axis=-1)[..., 0]  # (d, S, T)
            out[c, sl] = ll.reshape(ll.shape[0], -1) @ onehot
    return out, np.where(mask[..., None], prob_sum / (C * D), 0.0)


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
    return xr.DataTree.from_dict(groups)


def population_view(dt: xr.DataTree, group: str) -> xr.DataTree:
    """A group's population weights (and η), shaped like a single-subject posterior."""
    post = dt["posterior"].dataset.sel(group=group)
    out = {"w": post["pop_w"]}
    if "pop_action_bias" in post:
        out["action_bias"] = post["pop_action_bias"]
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
    return xr.DataTree.from_dict(
        {
            "posterior": xr.Dataset(out).drop_vars("group", errors="ignore"),
            "sample_stats": dt["sample_stats"].dataset,
            "observed_data": xr.Dataset({"action": ("step", np.zeros(n, np.int8))}),
        }
    )
