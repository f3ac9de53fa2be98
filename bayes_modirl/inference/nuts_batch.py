"""NUTS on many data sets at once, summarised by posterior means (recovery sweeps).

:func:`run_nuts_batch` compiles NUTS on :func:`~bayes_modirl.inference.model.modirl_model`
once (:func:`~bayes_modirl.inference.nuts_core.compile_nuts`) and runs the whole sampler
-- warm-up, draws, every chain -- for a chunk of data sets inside one compiled program. Each
data set keeps its own step-size and mass-matrix adaptation. Data sets sampled in lockstep
(``lanes``, :func:`jax.vmap`) cost, at every iteration, as much as the longest trajectory
among them, so by default they are sampled one after another (:func:`jax.lax.map`). Only
summaries come back (posterior mean and sd of
the weights, divergences), not the draws: this is for recovery studies such as the paper's
Fig. 4, not for inspecting one posterior (use :func:`~bayes_modirl.inference.nuts.run_nuts`
for that).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from functools import lru_cache, partial

import jax
import jax.numpy as jnp
import numpy as np

from bayes_modirl.inference._validate import check_alpha, check_eta
from bayes_modirl.inference.batch import BatchEstimate, batch_seeds, check_batch, map_chunks
from bayes_modirl.inference.model import ETA_PRIOR, modirl_model
from bayes_modirl.inference.nuts_core import NutsSettings, compile_nuts

__all__ = ["run_nuts_batch"]


@lru_cache(maxsize=16)
def _summariser(
    settings: NutsSettings,
    *,
    factorised: bool,
    eta_free: bool,
    lanes: int,
) -> Callable[..., dict[str, jax.Array]]:
    """The compiled sampler-and-summary of a chunk, built once per setting.

    Returns ``summarise(seeds, F, actions, mask, alpha, eta, eta_prior)`` with a leading
    chunk axis on the first four arguments.
    """
    sample = compile_nuts(
        partial(modirl_model, factorised=factorised),
        settings,
        sites=("w", "eta") if eta_free else ("w",),
    )

    @jax.jit
    def summarise(seeds, F, actions, mask, *shared) -> dict[str, jax.Array]:
        def one(seed, F, actions, mask):
            values, stats = sample(jax.random.key(seed), F, actions, mask, *shared)
            out = {
                "w": jnp.mean(values["w"], axis=(0, 1)),
                "w_sd": jnp.std(values["w"], axis=(0, 1)),
                "divergences": jnp.sum(stats["diverging"]),
                "acceptance_rate": jnp.mean(stats["acceptance_rate"]),
            }
            if eta_free:
                out["eta"] = jnp.mean(values["eta"])
                out["eta_sd"] = jnp.std(values["eta"])
            return out

        def group(args: tuple) -> dict[str, jax.Array]:
            return jax.vmap(one)(*args)

        # lanes data sets in lockstep (vmap), the groups of lanes one after another
        grouped = jax.tree.map(
            lambda x: x.reshape(-1, lanes, *x.shape[1:]), (seeds, F, actions, mask)
        )
        out = jax.lax.map(group, grouped)
        return jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), out)

    return summarise


def run_nuts_batch(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float | None = None,
    alpha: float | Sequence[float] = 1.0,
    sampler: NutsSettings | None = None,
    seed: int | Sequence[int] = 0,
    mask: np.ndarray | None = None,
    eta_prior: tuple[float, float] = ETA_PRIOR,
    factorised: bool = False,
    chunk: int = 32,
    lanes: int = 1,
    progress: bool | None = None,
) -> BatchEstimate:
    """Sample the posterior of B data sets with NUTS; return posterior means and sds.

    The model and its arguments are those of :func:`~bayes_modirl.inference.nuts.run_nuts`
    (the same for every data set). Draws are not those of ``run_nuts`` with the same seed
    (that function may collapse repeated rows and runs its own compiled program); they are
    draws from the same posterior.

    Parameters
    ----------
    F, actions : array_like, shapes (B, T, N, A) and (B, T)
        Unit Q-values and observed actions of every data set (as
        :func:`~bayes_modirl.inference.batch.check_batch` takes them).
    eta, alpha, eta_prior, factorised
        As in :class:`~bayes_modirl.inference.model.ModelOptions`.
    sampler : NutsSettings, optional
        Warm-up, draws, chains, step-size target and tree depth (default:
        :class:`~bayes_modirl.inference.nuts_core.NutsSettings`'s; a diagonal metric).
    mask : array_like of bool, shape (B, T), optional
        ``False`` for padding steps.
    seed : int or sequence of int
        One seed per data set, or a first seed ``s`` (data set ``b`` gets ``s + b``).
    chunk : int, default 32
        Data sets per compiled call (rounded up to a multiple of ``lanes``).
    lanes : int, default 1
        Data sets sampled in lockstep (:func:`jax.vmap`); the groups of ``lanes`` data
        sets in a chunk run one after another (:func:`jax.lax.map`). Lockstep shares the
        arithmetic but costs, at every iteration, the longest trajectory of the group: on
        a CPU one lane is fastest.
    progress : bool, optional
        As for :func:`~bayes_modirl.inference.batch.map_chunks`.

    Returns
    -------
    BatchEstimate
        ``w`` (B, N) posterior means, ``w_sd`` (B, N) posterior sds, ``eta`` (B,) the
        fixed eta or its posterior mean; ``details`` holds ``divergences`` (B,) (count over
        all chains), ``acceptance_rate`` (B,) (mean) and, when eta is free, ``eta_sd`` (B,).
    """
    start = time.perf_counter()
    F, actions, mask = check_batch(F, actions, mask)
    n_data, _, n_modules, _ = F.shape
    alpha_vec = check_alpha(alpha, n_modules)
    eta = check_eta(eta)
    seeds = batch_seeds(seed, n_data)
    lanes = max(1, min(int(lanes), n_data))
    summarise = _summariser(
        sampler or NutsSettings(),
        factorised=bool(factorised),
        eta_free=eta is None,
        lanes=lanes,
    )
    shared = (
        jnp.asarray(alpha_vec),
        None if eta is None else jnp.asarray(eta),
        (jnp.asarray(eta_prior[0]), jnp.asarray(eta_prior[1])),
    )

    def run(s_c: np.ndarray, F_c: np.ndarray, a_c: np.ndarray, m_c: np.ndarray):
        return summarise(jnp.asarray(s_c), jnp.asarray(F_c), a_c, m_c, *shared)

    out = map_chunks(
        run,
        (seeds, F, actions, mask),
        chunk=chunk,
        multiple=lanes,
        progress=progress,
        desc="NUTS fits",
    )
    details = {
        "divergences": out["divergences"].astype(np.int64),
        "acceptance_rate": out["acceptance_rate"].astype(np.float64),
    }
    if eta is None:
        details["eta_sd"] = out["eta_sd"].astype(np.float64)
    return BatchEstimate(
        method="nuts",
        w=out["w"].astype(np.float64),
        eta=np.full(n_data, eta) if eta is not None else out["eta"].astype(np.float64),
        converged=np.ones(n_data, bool),
        seconds=time.perf_counter() - start,
        w_sd=out["w_sd"].astype(np.float64),
        details=details,
    )
