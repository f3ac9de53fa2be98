"""NUTS on the NumPyro model, compiled once per data shape.

:func:`run_nuts` samples the posterior of :func:`~bayes_modirl.inference.model.modirl_model`
with NumPyro's NUTS kernel and returns an ArviZ DataTree (see
:mod:`bayes_modirl.inference._datatree` for its layout).

The chains are the program of :func:`~bayes_modirl.inference.nuts_core.chains_program`,
compiled once per data shape: its data (``F`` and the action counts of its rows, alpha, a
fixed eta, the eta prior) are traced arguments; steps that are not collapsed are rows of their
own with a single count, and the rows are put on the last axis, where the likelihood
vectorises best (:func:`~bayes_modirl.inference.likelihood.counts_log_likelihood`). A second
fit with arrays of the same shape and the same sampler settings therefore reuses the compiled
program and costs only the sampling arithmetic. The rows are padded (with zero counts) to a
shape bucket (:func:`~bayes_modirl.inference.sufficient.bucket_size`, four sizes per
doubling), so data sets of similar length share one compilation as well; pad subjects to a
common number of steps to share it exactly. By default (``"parallel"``) the chains are shared
out over the CPU cores this process may use, one thread per group, each group running its
chains one after another; ``"sequential"`` runs all chains in the calling thread and
``"vectorized"`` in lockstep (:func:`jax.vmap`). Chain c always starts from
``fold_in(key, c)`` (:func:`~bayes_modirl.inference.nuts_core.chain_keys`), so the draws are
the same whichever way the chains are run, and no device count is set here.

Long recordings
---------------
From :data:`~bayes_modirl.inference.sufficient.COLLAPSE_MIN_STEPS` steps on, the steps are
collapsed by default to their distinct feature rows with per-action counts, an exact
sufficient statistic (:mod:`bayes_modirl.inference.sufficient`), whenever that makes the
sampled arrays smaller; each gradient then costs by distinct rows, not by steps, and the
posterior is the same. Collapsed data can also be given directly (``counts``). The pointwise
log-likelihood and posterior-predictive groups hold one value per step and draw; by default
they are attached only while that is at most :data:`MAX_POINTWISE` values.

``constant_data`` holds ``F`` per step, or for collapsed data ``F`` per distinct row (dim
``row``) and ``step_row`` (the row of each step). With free γ, ``constant_data`` ``F`` holds
the features at the posterior mean of γ and ``states`` (step, module) the state indices; the
pointwise log-likelihood and the predictive draws use each draw's own γ.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from bayes_modirl.errors import InputError
from bayes_modirl.inference import sufficient
from bayes_modirl.inference._datatree import build_datatree, fit_attrs
from bayes_modirl.inference._validate import (
    check_action_bias,
    check_alpha,
    check_data,
    check_eta,
    check_modules,
)
from bayes_modirl.inference.chains import available_cores
from bayes_modirl.inference.gamma_splines import FreeGamma, GammaSplines, free_gamma_attrs
from bayes_modirl.inference.model import ModelOptions, modirl_model
from bayes_modirl.inference.nuts_core import ChainMethod, NutsSettings, chain_keys, chains_program
from bayes_modirl.inference.sufficient import (
    COLLAPSE_MIN_STEPS,
    Collapsed,
    bucket_size,
    check_counts,
    expand_counts,
    one_hot_counts,
    pad_rows,
    rows_last,
)

__all__ = [
    "MAX_POINTWISE",
    "NUTS_SETTINGS",
    "THREADS_MAX_BYTES",
    "X64_MIN_STEPS",
    "check_gamma_range",
    "nuts_arguments",
    "run_nuts",
    "state_codes",
]

MAX_POINTWISE: int = 100_000_000
"""Most values (chains x draws x steps) of a default pointwise group (0.4 GB in float32)."""

X64_MIN_STEPS: int = 65_536
"""Fewest steps for which NUTS samples in float64 by default (``x64`` of :func:`run_nuts`).

The log density of T steps is of order T nats, and float32 resolves it only to about
``T * 6e-8`` nats: from some 10^5 steps on, that rounding is as large as the energy changes
NUTS must see, and the step size collapses. On a CPU float64 costs about as much as float32.
"""

THREADS_MAX_BYTES: int = 128 * 1024
"""Largest per-row array (actions x rows) for which ``"parallel"`` runs chains in threads.

Beyond it the chains run in the calling thread. Each leapfrog step allocates and frees
temporaries of that size; above glibc's mmap threshold (128 KiB) those made in other threads
land in per-thread malloc arenas, which fragment and hold on to freed memory (several GB
over a fit of 10^6 steps), while in one thread they are returned to the system.
"""


@partial(jax.jit, static_argnames=("settings", "factorised"))
def _sample(
    keys: jax.Array,
    chain_ids: jax.Array,
    F: jax.Array,
    counts: jax.Array,
    alpha: jax.Array,
    eta: jax.Array | None,
    eta_prior: tuple[jax.Array, jax.Array],
    bias_scale: jax.Array | None,
    gamma: tuple[jax.Array, jax.Array, jax.Array, jax.Array] | None,
    *,
    settings: NutsSettings,
    factorised: bool,
) -> tuple[dict[str, jax.Array], dict[str, jax.Array]]:
    """NUTS chains, one per key in ``keys`` (C,): constrained draws and statistics (C, D, ...).

    The data are rows last: ``F`` (N, A, U) and action counts (A, U); with ``gamma`` (the
    splines' knots and coefficients and the prior's range), ``F`` holds state indices (see
    :func:`modirl_model`).
    """
    program = chains_program(
        partial(modirl_model, factorised=factorised),
        settings,
        sites=("w", "eta", "action_bias", "gamma"),
    )
    model_args = (F, None, None, alpha, eta, eta_prior, counts, bias_scale, gamma)
    return program(keys, 0, None, None, chain_ids, *model_args)


_TRACE_LOCK = threading.Lock()


def _n_threads(chain_method: ChainMethod, chains: int, row_bytes: int) -> int:
    """Threads that run the chains: one per core (at most one per chain) for small data."""
    if chain_method != "parallel" or row_bytes > THREADS_MAX_BYTES:
        return 1
    return min(chains, available_cores())


def _sample_chains(
    keys: jax.Array, args: tuple, wide: bool, n_groups: int, **settings
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """:func:`_sample` for all chains, shared out over ``n_groups`` threads.

    XLA releases the interpreter while it computes, so threads run chains side by side.
    Returns NumPy arrays, chains first, in the order of ``keys``.
    """

    def run(group: np.ndarray) -> tuple[dict, dict]:
        # the float64 switch belongs to the thread, so it is entered in each
        with jax.enable_x64(wide):
            # NumPyro's handler stack is global, so two threads must not trace the model
            # at once: trace, compile and dispatch under a lock, then compute unlocked
            # (JAX dispatches asynchronously)
            with _TRACE_LOCK:
                out = _sample(keys[group], jnp.asarray(group), *args, **settings)
            return jax.tree.map(np.asarray, out)

    groups = np.array_split(np.arange(len(keys)), n_groups)
    if n_groups == 1:
        return run(groups[0])
    with ThreadPoolExecutor(n_groups) as pool:
        parts = list(pool.map(run, groups))
    return jax.tree.map(lambda *xs: np.concatenate(xs), *parts)


def _collapsed_if_it_pays(
    F: np.ndarray, actions: np.ndarray, mask: np.ndarray, wanted: bool | None
) -> Collapsed | None:
    """The collapsed data, or ``None`` to sample step by step (see the module docstring)."""
    if wanted is False or (wanted is None and mask.sum() < COLLAPSE_MIN_STEPS):
        return None
    rows = sufficient.collapse(F, actions, mask)
    if wanted is None and bucket_size(rows.n_rows) >= bucket_size(len(F)):
        return None
    return rows


def state_codes(tables: GammaSplines, states: np.ndarray | None) -> np.ndarray:
    """Module state indices coded as a feature-shaped array for a free-γ model.

    Parameters
    ----------
    tables : GammaSplines
        The splines the model uses (for the number of actions and states).
    states : array_like of int, shape (T, N)
        Module state indices of every step.

    Returns
    -------
    numpy.ndarray
        Shape (T, N, A), float: ``states`` repeated over the action axis (the ``F`` of
        :func:`~bayes_modirl.inference.model.modirl_model` with ``gamma_tables``).
    """
    if states is None:
        raise InputError("a free-gamma fit needs the module states (states=)")
    states = np.asarray(states)
    n = len(tables.names)
    if states.ndim != 2 or states.shape[1] != n or not np.issubdtype(states.dtype, np.integer):
        raise InputError(f"states must be integers of shape (T, {n}), got {states.shape}")
    if states.size and (states.min() < 0 or np.any(states.max(axis=0) >= tables.sizes)):
        raise InputError(f"state indices must lie below each module's size {tables.sizes}")
    return np.repeat(states[:, :, None].astype(float), tables.n_actions, axis=2)


def check_gamma_range(
    tables: GammaSplines, gamma_range: tuple[float, float] | None
) -> tuple[float, float]:
    """The prior range of a free γ: inside the spline grid (default: the grid's range)."""
    if gamma_range is None:
        return tables.low, tables.high
    low, high = (float(x) for x in gamma_range)
    if not (tables.low - 1e-9 <= low < high <= tables.high + 1e-9):
        raise InputError(
            f"the gamma prior range must lie inside the Q-table grid "
            f"[{tables.low}, {tables.high}], got [{low}, {high}]"
        )
    return low, high


def _pointwise(flag: bool | None, n_values: int) -> bool:
    return n_values <= MAX_POINTWISE if flag is None else bool(flag)


NUTS_SETTINGS = NutsSettings(warmup=500, draws=1000, chains=4, dense_mass=True)
"""The default sampler settings of :func:`run_nuts`. The dense mass matrix: with a free eta
the posterior is a ridge (only ``beta = eta * w`` is well identified), which a dense metric
crosses in far fewer leapfrog steps; it costs nothing with N + 1 parameters."""


def run_nuts(
    F: np.ndarray | None,
    actions: np.ndarray | None,
    *,
    model: ModelOptions | None = None,
    sampler: NutsSettings = NUTS_SETTINGS,
    seed: int = 0,
    mask: np.ndarray | None = None,
    counts: np.ndarray | None = None,
    collapse: bool | None = None,
    modules: Sequence[str] | None = None,
    x64: bool | None = None,
    pointwise: bool | None = None,
    gamma: FreeGamma | None = None,
) -> xr.DataTree:
    """Sample the posterior of the module weights (and eta, and the γ) with NUTS.

    Parameters
    ----------
    F : array_like, shape (T, N, A), or None
        Unit Q-values ``F[t, n, a]``; with ``counts``, the distinct rows (U, N, A);
        ``None`` with ``gamma`` (then its states give the data).
    actions : array_like of int, shape (T,), or None
        Observed actions; ``None`` when ``counts`` are given.
    model : ModelOptions, optional
        η fixed or free and its prior, the weights' prior, the action bias, the factorised
        likelihood (:class:`~bayes_modirl.inference.model.ModelOptions`).
    sampler : NutsSettings, default :data:`NUTS_SETTINGS`
        :class:`~bayes_modirl.inference.nuts_core.NutsSettings`; ``"parallel"`` chains run
        in threads for data of at most :data:`THREADS_MAX_BYTES` per row array (else as
        ``"sequential"``; the root attribute ``threads`` says how many ran).
    seed : int
        Seed of the PRNG key; the same seed and data give the same draws.
    mask : array_like of bool, shape (T,), optional
        ``False`` for padding steps.
    counts : array_like of int, shape (U, A), optional
        Collapsed data instead of ``actions``: ``counts[u, a]`` steps had row ``F[u]`` and
        took action ``a`` (see :mod:`bayes_modirl.inference.sufficient`). The DataTree then
        describes the ``counts.sum()`` steps ordered by row and action.
    collapse : bool, optional
        Sample on the data collapsed to distinct rows (``True``), step by step (``False``),
        or (``None``, default) as the module docstring says. The posterior is the same.
    modules : sequence of str, optional
        Module names for the ``module`` coordinate.
    x64 : bool, optional
        Sample in float64 (``True``) or float32 (``False``). Default: float64 from
        :data:`X64_MIN_STEPS` steps on (why: see there).
    pointwise : bool, optional
        Attach the pointwise log-likelihood and posterior-predictive actions (one value per
        chain, draw and step). Default: when that is at most :data:`MAX_POINTWISE` values
        (with free γ, values times modules, which the features of every draw take).
    gamma : FreeGamma, optional
        Infer every module's discount factor, with the Q-tables as splines in γ
        (:class:`~bayes_modirl.inference.gamma_splines.FreeGamma`: the splines, the module
        states of every step, the prior's range; see :mod:`bayes_modirl.inference.model`).
        Long recordings are then collapsed on the state indices (distinct tuples of module
        states, exact for every γ).

    Returns
    -------
    xarray.DataTree
        ``posterior`` (``w``, ``beta``, ``eta`` when free, ``action_bias``, ``gamma``),
        ``sample_stats`` (:data:`~bayes_modirl.inference.nuts_core.STATS`, ``tree_depth``,
        ``reached_max_tree_depth``), ``log_likelihood``, ``posterior_predictive``,
        ``observed_data``, ``constant_data`` (see the module docstring) and the
        configuration in the root attributes (``n_rows``: the rows sampled on,
        ``collapsed``: whether they were distinct rows).

    Raises
    ------
    InputError
        For bad arrays or arguments, or an action bias with the factorised likelihood.
    """
    m, settings = model or ModelOptions(), sampler
    bias_scale = check_action_bias(m.action_bias, m.action_bias_scale, m.factorised)
    F, gamma_args, gamma_bounds = _sampled_gamma(gamma, F, counts)
    F, actions, mask, rows = _nuts_data(F, actions, mask, counts, collapse)
    modules = check_modules(modules, F.shape[1])
    alpha_vec = check_alpha(m.alpha, F.shape[1])
    eta = check_eta(m.eta)
    n_real = int(mask.sum())
    wide = n_real >= X64_MIN_STEPS if x64 is None else bool(x64)
    key_sample, key_predict = jax.random.split(jax.random.key(seed))
    draws_out, stats, n_threads = _draw(
        _sampled_rows(F, actions, mask, rows),
        (alpha_vec, eta, *m.eta_prior, bias_scale),
        (gamma_args, gamma_bounds),
        settings,
        m.factorised,
        key_sample,
        wide,
    )
    attrs = fit_attrs(
        "nuts",
        modules,
        **_model_attrs(alpha_vec, eta, m, bias_scale),
        seed=seed,
        **dataclasses.asdict(settings),
        threads=n_threads,
        collapsed=rows is not None,
        n_rows=n_real if rows is None else rows.n_rows,
        float64=wide,
        **({} if gamma is None else free_gamma_attrs(gamma.tables, *gamma_bounds)),
    )
    n_values = settings.chains * settings.draws * n_real * (1 if gamma is None else F.shape[1])
    return build_datatree(
        posterior=draws_out,
        sample_stats=stats,
        F=F if rows is None else rows.F,
        actions=actions,
        mask=mask,
        modules=modules,
        model=dataclasses.replace(m, alpha=alpha_vec, eta=eta),
        key=key_predict,
        attrs=attrs,
        pointwise=_pointwise(pointwise, n_values),
        step_row=None if rows is None else rows.step_row,
        gamma=None if gamma_args is None else (*gamma_args, *gamma_bounds),
    )


_SAMPLER_KEYS = tuple(f.name for f in dataclasses.fields(NutsSettings))
_MODEL_KEYS = ("eta_prior", "action_bias", "action_bias_scale", "factorised")


def nuts_arguments(
    *,
    eta: float | None = None,
    alpha: float | Sequence[float] = 1.0,
    gamma_tables: GammaSplines | None = None,
    states: np.ndarray | None = None,
    gamma: FreeGamma | None = None,
    **options: Any,
) -> dict[str, Any]:
    """The arguments of :func:`run_nuts` from flat keyword options, as ``fit`` takes them.

    ``draws``, ``warmup``, ``chains``, ``target_accept``, ``max_tree_depth``,
    ``dense_mass`` and ``chain_method`` go into ``sampler`` (from :data:`NUTS_SETTINGS`);
    ``eta``, ``alpha``, ``eta_prior``, ``action_bias``, ``action_bias_scale`` and
    ``factorised`` into ``model``; ``gamma_tables``, ``states`` and ``gamma_range`` into
    ``gamma`` (or ``gamma`` as it is); ``log_likelihood`` / ``posterior_predictive`` into
    ``pointwise``. The rest
    (``seed``, ``mask``, ``modules``, ``collapse``, ``x64``, ...) stay as they are.
    """
    sampler = {k: options.pop(k) for k in _SAMPLER_KEYS if k in options}
    model = {k: options.pop(k) for k in _MODEL_KEYS if k in options}
    given = FreeGamma.given(gamma_tables, states, options.pop("gamma_range", None))
    flags = [options.pop(k) for k in ("log_likelihood", "posterior_predictive") if k in options]
    if flags:  # both groups or neither: either one asked for gives both
        options["pointwise"] = None if all(f is None for f in flags) else any(flags)
    return {
        "model": ModelOptions(eta=eta, alpha=alpha, **model),
        "sampler": dataclasses.replace(NUTS_SETTINGS, **sampler),
        "gamma": gamma if given is None else given,
        **options,
    }


def _model_attrs(
    alpha: np.ndarray, eta: float | None, m: ModelOptions, bias_scale: float | None
) -> dict:
    """Root attributes of the model's options (those of ``m``, checked)."""
    free = eta is None
    return {
        "alpha": alpha,
        "eta": eta,
        "eta_prior_loc": m.eta_prior[0] if free else None,
        "eta_prior_scale": m.eta_prior[1] if free else None,
        "action_bias": bias_scale is not None,
        "action_bias_scale": bias_scale,
        "factorised": m.factorised,
    }


def _sampled_gamma(
    gamma: FreeGamma | None, F: np.ndarray | None, counts: np.ndarray | None
) -> tuple[np.ndarray | None, tuple | None, tuple[float, float]]:
    """``F``, or the state codes a free-γ fit samples on, shape (T, N, A) (see
    :func:`state_codes`); the splines' arrays (``None`` without γ); the prior's range."""
    if gamma is None:
        return F, None, (0.5, 0.99)
    if counts is not None or F is not None:
        raise InputError("with free gamma give the module states (states=), not F or counts")
    bounds = check_gamma_range(gamma.tables, gamma.range)
    return state_codes(gamma.tables, gamma.states), gamma.tables.spline_arrays(), bounds


def _sampled_rows(
    F: np.ndarray, actions: np.ndarray, mask: np.ndarray, rows: Collapsed | None
) -> tuple[np.ndarray, np.ndarray]:
    """One form for the sampler: rows (distinct, or one per step) with action counts, padded
    to a shape bucket and transposed to rows last, ``F`` (N, A, U) and counts (A, U)."""
    F_rows, counts_rows = (
        (F, one_hot_counts(actions, mask, F.shape[2])) if rows is None else rows[:2]
    )
    return rows_last(*pad_rows(bucket_size(len(F_rows)), F_rows, counts_rows))


def _draw(
    data: tuple[np.ndarray, np.ndarray],
    priors: tuple,
    gamma: tuple,
    settings: NutsSettings,
    factorised: bool,
    key: jax.Array,
    wide: bool,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], int]:
    """The chains' draws and statistics (C, D, ...), and the threads that ran them.

    ``data`` are the padded rows, last: ``F`` (N, A, U) and counts (A, U); ``priors``
    ``(alpha, eta, eta_prior_loc, eta_prior_scale, bias_scale)``; ``gamma`` the splines'
    arrays (or ``None``) and the prior's bounds.
    """
    dtype = jnp.float64 if wide else jnp.float32
    gamma_args, bounds = gamma
    alpha, eta, loc, scale, bias_scale = priors
    with jax.enable_x64(wide):

        def as_dtype(x: Any) -> jax.Array | None:
            return None if x is None else jnp.asarray(x, dtype)

        splines = None if gamma_args is None else tuple(map(as_dtype, (*gamma_args, *bounds)))
        args = (*map(as_dtype, (*data, alpha, eta)), (as_dtype(loc), as_dtype(scale)))
        args = (*args, as_dtype(bias_scale), splines)
    n_threads = _n_threads(settings.chain_method, settings.chains, args[1].nbytes)
    draws, stats = _sample_chains(
        chain_keys(key, settings.chains),
        args,
        wide,
        n_threads,
        settings=settings,
        factorised=bool(factorised),
    )
    stats = {k: np.asarray(v) for k, v in stats.items()}
    stats["tree_depth"] = np.floor(np.log2(np.maximum(stats["n_steps"], 1))).astype(int) + 1
    stats["reached_max_tree_depth"] = stats["tree_depth"] >= settings.max_tree_depth
    return {k: np.asarray(v) for k, v in draws.items()}, stats, n_threads


def _nuts_data(
    F: np.ndarray,
    actions: np.ndarray | None,
    mask: np.ndarray | None,
    counts: np.ndarray | None,
    collapse: bool | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Collapsed | None]:
    """The checked steps ``F`` (T, N, A), ``actions`` (T,), ``mask`` (T,), and their
    collapsed rows (or ``None`` to sample step by step)."""
    if counts is not None:
        if actions is not None or mask is not None:
            raise InputError("give either actions (and a mask) or counts, not both")
        F, counts = check_counts(F, counts)
        actions, step_row = expand_counts(counts)
        return F, actions, np.ones(len(actions), bool), Collapsed(F, counts, step_row)
    if actions is None:
        raise InputError("actions are missing (give actions, or counts for collapsed data)")
    F, actions, mask = check_data(F, actions, mask)
    return F, actions, mask, _collapsed_if_it_pays(F, actions, mask, collapse)
