"""Variational inference: an approximate posterior fitted with NumPyro's SVI, and its check.

:func:`sample_vi` fits an automatic guide (a Gaussian on the unconstrained latent space) to
any NumPyro model by maximising the ELBO, draws from it, and measures how far the draws are
from the posterior with the Pareto-smoothed importance-sampling diagnostic of Yao et al.
(2018, "Yes, but did it work?"): the importance ratios
``log r = log p(θ, y) − log q(θ)`` of the draws are smoothed with a generalised Pareto tail
(ArviZ's PSIS) and the fitted shape ``k̂`` of that tail says whether the approximation can be
trusted:

- ``k̂ ≤ 0.5``: the draws are close to the posterior;
- ``0.5 < k̂ ≤ 0.7`` (:data:`KHAT_NOTE`, :data:`KHAT_WARN`): usable for means, but tails and
  intervals may be off; importance weighting with ``log_weights`` corrects them;
- ``k̂ > 0.7``: the approximation is not reliable; use NUTS.

:func:`vi_problems` turns ``k̂`` into those words. The draws come out shaped like one NUTS
chain, ``(1, draws, ...)``, for the same DataTree code.

Both densities of a ratio are taken at the same constrained value θ, each with the Jacobian
of the same transform from the unconstrained space (the guide's ``log q`` includes it, the
model's ``log p`` does not need it), so ``log r`` equals the ratio on the unconstrained
space, ``−U(z) − log q(z)`` with ``U`` NumPyro's potential energy (a test checks it).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy.special

__all__ = [
    "GUIDES",
    "KHAT_NOTE",
    "KHAT_WARN",
    "MIN_DRAWS",
    "ViSettings",
    "sample_vi",
    "vi_problems",
]

#: Guides of :func:`sample_vi`.
GUIDES: tuple[str, ...] = ("lowrank", "meanfield", "flow")
#: Above this Pareto k̂ the approximate posterior is not reliable (Yao et al. 2018).
KHAT_WARN: float = 0.7
#: Above this Pareto k̂ (and up to :data:`KHAT_WARN`) the draws' tails may be off.
KHAT_NOTE: float = 0.5
#: Fewest draws from which PSIS fits a tail (its tail of ``min(0.2 D, 3 √D)`` draws needs 5).
MIN_DRAWS: int = 25
#: The step size at the last optimisation step, relative to the first.
FINAL_RATE: float = 0.1
#: Draws whose densities are evaluated at once (bounds the memory of a large model).
_BATCH = 100


@dataclasses.dataclass(frozen=True)
class ViSettings:
    """A variational fit's settings (see :func:`sample_vi`).

    Attributes
    ----------
    steps : int
        Optimisation steps.
    guide : str
        One of :data:`GUIDES`.
    """

    steps: int = 5000
    guide: str = "lowrank"

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ValueError(f"VI needs at least one optimisation step, got {self.steps}")


def _guide(
    model: Callable[..., None],
    guide: str,
    rank: int | None,
    init_values: dict[str, np.ndarray] | None = None,
) -> Any:
    """The automatic guide named ``guide`` for ``model``, centred at first on
    ``init_values`` where given (NumPyro's default start elsewhere)."""
    from numpyro.infer import autoguide, init_to_median, init_to_value

    init = (
        init_to_median
        if init_values is None
        else init_to_value(values={k: jnp.asarray(v) for k, v in init_values.items()})
    )
    if guide == "lowrank":
        return autoguide.AutoLowRankMultivariateNormal(model, rank=rank, init_loc_fn=init)
    if rank is not None:
        raise ValueError(f"rank applies to the lowrank guide, not {guide!r}")
    if guide == "meanfield":
        return autoguide.AutoNormal(model, init_loc_fn=init)
    if guide == "flow":
        return autoguide.AutoIAFNormal(model, init_loc_fn=init)
    raise ValueError(f"guide must be one of {GUIDES}, got {guide!r}")


def _schedule(learning_rate: float, steps: int) -> Callable[[jax.Array], jax.Array]:
    """Adam's step size at step ``i``: ``learning_rate``, decaying geometrically to
    ``learning_rate * FINAL_RATE`` at the last step."""
    return lambda i: learning_rate * FINAL_RATE ** (i / max(steps - 1, 1))


def _as_jax(args: tuple) -> tuple:
    """Arrays of the model's arguments as JAX arrays (so that jit does not embed them)."""
    return tuple(jnp.asarray(a) if isinstance(a, np.ndarray) else a for a in args)


def sample_vi(
    model: Callable[..., None],
    model_args: tuple,
    model_kwargs: dict | None = None,
    *,
    draws: int = 1000,
    steps: int = 5000,
    seed: int = 0,
    guide: str = "lowrank",
    rank: int | None = None,
    learning_rate: float = 0.01,
    progress: bool = False,
    init_values: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict]:
    """Fit an approximate posterior with NumPyro SVI and draw from it.

    Parameters
    ----------
    model : callable
        A NumPyro model; observed data enter through ``model_args`` / ``model_kwargs``.
    model_args : tuple
        Positional arguments of the model (NumPy arrays are passed as JAX arrays).
    model_kwargs : dict, optional
        Keyword arguments of the model (static values, e.g. sizes and switches).
    draws : int, default 1000
        Draws from the fitted guide.
    steps : int, default 5000
        Optimisation steps (one jit-compiled ``lax.scan``, or a Python loop with a progress
        bar).
    seed : int, default 0
        Seed of the optimisation (``fold_in(key(seed), 0)``) and of the draws
        (``fold_in(key(seed), 1)``); the same seed gives identical results.
    guide : {"lowrank", "meanfield", "flow"}
        ``"lowrank"``: a multivariate normal with a low-rank-plus-diagonal covariance
        (``AutoLowRankMultivariateNormal``); ``"meanfield"``: independent normals
        (``AutoNormal``); ``"flow"``: an inverse autoregressive flow (``AutoIAFNormal``,
        slower; at least two latent dimensions). All act on the unconstrained latent space.
    rank : int, optional
        Rank of the ``"lowrank"`` covariance factor; default NumPyro's, ``round(√D)`` for
        ``D`` unconstrained latent dimensions.
    learning_rate : float, default 0.01
        First step size of the Adam optimiser; it decays geometrically to
        ``learning_rate * FINAL_RATE`` (a tenth) at the last step, which settles the
        final parameters (a constant step size leaves them jittering by about its size).
    progress : bool, default False
        A progress bar over the optimisation steps (as NumPyro's; the same steps).
    init_values : dict, optional
        Starting values (constrained) of the guide's location for some sites (NumPyro's
        ``init_to_value``; the others start at their prior medians). A start near the
        posterior matters for models with parameters whose posterior is far narrower than
        their prior, where Adam's small steps would otherwise not get there.

    Returns
    -------
    samples : dict of str to numpy.ndarray
        Every latent sample site and every deterministic site of the model, on the
        constrained scale, each of shape ``(1, draws, *site_shape)`` (a chain axis of 1, like a
        single NUTS chain). Observed sites and factors are left out.
    info : dict
        ``"khat"`` (float): the PSIS Pareto k̂ of the importance ratios
        ``log p(θ, y) − log q(θ)`` of the draws (``inf`` when a ratio is not a number,
        ``nan`` with fewer than :data:`MIN_DRAWS` draws);
        ``"log_weights"`` (numpy.ndarray, shape (draws,)): their Pareto-smoothed log
        weights, normalised (``exp`` sums to 1), for importance-weighted estimates (equal
        weights when a ratio is not a number, unsmoothed with too few draws);
        ``"elbo"`` (numpy.ndarray, shape (steps,)): the loss, the negative ELBO, at every
        step; ``"guide"`` (str); ``"steps"`` (int); ``"seconds"`` (float): wall time of
        fitting, drawing and checking.

    Raises
    ------
    ValueError
        For an unknown ``guide`` or a ``rank`` given to another guide.

    Notes
    -----
    The loss is NumPyro's ``Trace_ELBO`` with one particle per step. Read ``info`` with
    :func:`vi_problems`.
    """
    from arviz_stats.base import array_stats
    from numpyro.infer import SVI, Trace_ELBO
    from numpyro.optim import Adam

    start = time.perf_counter()
    model_kwargs = dict(model_kwargs or {})
    args = _as_jax(tuple(model_args))
    q = _guide(model, guide, rank, init_values)
    svi = SVI(model, q, Adam(_schedule(learning_rate, steps)), Trace_ELBO())
    key = jax.random.key(seed)
    if progress:
        params, losses = _optimise_with_progress(svi, jax.random.fold_in(key, 0), steps, args,
                                                 model_kwargs)  # fmt: skip
    else:
        result = svi.run(jax.random.fold_in(key, 0), steps, *args, progress_bar=False,
                         **model_kwargs)  # fmt: skip
        params, losses = result.params, np.asarray(result.losses)
    keys = jax.random.split(jax.random.fold_in(key, 1), draws)
    log_q, log_p, sites = _draw(model, q, params, args, model_kwargs, keys)
    log_ratio = np.asarray(log_p, np.float64) - np.asarray(log_q, np.float64)
    if not np.all(np.isfinite(log_ratio)):  # outside the model's support, or overflow
        log_weights, khat = np.full(draws, -math.log(draws)), math.inf
    elif draws < MIN_DRAWS:  # too few draws for PSIS to fit a tail
        log_weights, khat = log_ratio - scipy.special.logsumexp(log_ratio), math.nan
    else:
        log_weights, khat = array_stats.psislw(log_ratio, r_eff=1.0)
        khat = float(khat)
    samples = {name: np.asarray(v)[None] for name, v in sites.items()}
    info = {
        "khat": khat,
        "elbo": losses,
        "guide": guide,
        "steps": int(steps),
        "seconds": time.perf_counter() - start,
        "log_weights": np.asarray(log_weights, np.float64),
    }
    return samples, info


def _optimise_with_progress(
    svi: Any, key: jax.Array, steps: int, args: tuple, kwargs: dict[str, Any]
) -> tuple[dict[str, Any], np.ndarray]:
    """NumPyro's ``SVI.run`` with its progress bar, the same steps from the same key, but
    the losses (steps,) gathered on the host: ``SVI.run`` stacks them with ``jnp.stack``,
    a program of ``steps`` inputs whose compilation takes longer than the fit (15 s for
    5,000 steps). Returns the final parameters and the losses."""
    from tqdm.auto import trange

    state = svi.init(key, *args, **kwargs)
    update = jax.jit(lambda st: svi.update(st, *args, **kwargs))
    losses = []
    with trange(1, steps + 1, desc="VI", leave=False) as bar:
        every = max(steps // 20, 1)
        for i in bar:
            state, loss = update(state)
            losses.append(loss)
            if i % every == 0:  # the batch to the host at once, not a wait at every step
                losses[i - every :] = jax.device_get(losses[i - every :])
                bar.set_postfix_str(f"loss {float(np.mean(losses[i - every :])):.4f}")
    return svi.get_params(state), np.asarray(jax.device_get(losses), float)


def _draw(
    model: Callable[..., None],
    guide: Any,
    params: dict[str, Any],
    args: tuple,
    kwargs: dict[str, Any],
    keys: jax.Array,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Draws from a fitted guide and the two densities at each.

    Returns ``log q(θ)`` (D,), the guide's density with its transforms' Jacobians,
    ``log p(θ, y)`` (D,), the model's joint density (observed sites and factors included),
    and every latent and deterministic site of the model at the draws, (D, *site shape),
    for D = ``len(keys)`` draws, evaluated in batches of :data:`_BATCH` under one jit.
    """
    from numpyro.handlers import seed
    from numpyro.infer.util import get_importance_trace

    def one(k: jax.Array) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
        model_tr, guide_tr = get_importance_trace(
            model, seed(guide, rng_seed=k), args, kwargs, params
        )
        log_q, log_p = (
            sum((jnp.sum(s["log_prob"]) for s in tr.values() if s["type"] == "sample"), 0.0)
            for tr in (guide_tr, model_tr)
        )
        sites = {
            name: s["value"]
            for name, s in model_tr.items()
            if (s["type"] == "sample" and not s["is_observed"]) or s["type"] == "deterministic"
        }
        return log_q, log_p, sites

    batch = min(_BATCH, len(keys))
    log_q, log_p, sites = jax.jit(lambda ks: jax.lax.map(one, ks, batch_size=batch))(keys)
    return np.asarray(log_q), np.asarray(log_p), {k: np.asarray(v) for k, v in sites.items()}


def vi_problems(info: dict) -> list[str]:
    """Problems of a variational fit in plain words, each with a remedy.

    Parameters
    ----------
    info : dict
        The ``info`` of :func:`sample_vi` (its ``"khat"``, and ``"elbo"`` if present).

    Returns
    -------
    list of str
        Empty when ``k̂ ≤`` :data:`KHAT_NOTE` and the loss is finite; a warning when
        ``k̂ >`` :data:`KHAT_WARN` (or infinite): the approximation is not reliable, use
        NUTS; a milder note when ``KHAT_NOTE < k̂ ≤ KHAT_WARN``: means are usable, tails and
        intervals may be off; a note when k̂ is NaN (too few draws to check); and a
        warning when the final loss is not finite.
    """
    problems = []
    khat = float(info["khat"])
    if math.isnan(khat):
        problems.append(
            f"the reliability of the variational approximation was not checked (Pareto "
            f"k-hat needs at least {MIN_DRAWS} draws); draw more, or use NUTS (--method nuts)"
        )
    elif khat > KHAT_WARN:  # also inf
        problems.append(
            f"the variational approximation is not reliable (Pareto k-hat {khat:.2f} > "
            f"{KHAT_WARN}): its draws differ too much from the posterior for means or "
            "intervals to be trusted; use NUTS (--method nuts)"
        )
    elif khat > KHAT_NOTE:
        problems.append(
            f"the variational approximation is rough (Pareto k-hat {khat:.2f} > {KHAT_NOTE}):"
            " posterior means are usable, but intervals and tails may be off; check them "
            "with NUTS (--method nuts) before relying on them"
        )
    elbo = info.get("elbo")
    if elbo is not None and np.size(elbo) and not np.isfinite(np.asarray(elbo)[-1]):
        problems.append(
            "the variational optimisation ended at a loss that is not a number: the fit "
            "failed; use NUTS (--method nuts), or a smaller learning rate"
        )
    return problems
