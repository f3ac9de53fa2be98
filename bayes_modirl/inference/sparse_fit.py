"""The sparse-recording estimator: one walker's fit with the decisions between samples summed out.

:func:`fit_walker` fits one walker's trials
(:class:`~bayes_modirl.inference.sparse_trial.SparseTrial`, immutable) through a world it
sees only as a :class:`~bayes_modirl.inference.sparse_trial.SparseWorld`:

1. a pilot: every interval started at its recorded sample, the sway absorbed by a wide
   emission (:data:`SIGMA`), the lattice's offsets profiled twice
   (:func:`~bayes_modirl.inference.sparse_profiles.profile`);
2. with the body hidden (``hidden``, the default of ``fit_sparse``): the gait frequency and
   the walking speed, then twice the body filtered and the estimate refitted along it
   (the offsets profiled and the speed chosen again after the first), and the final fit
   with the decisions' states averaged over the body's uncertainty and the likely offsets
   summed over (:func:`fit_hidden`); the trials the world's actions do not explain are
   found (:func:`~bayes_modirl.inference.sparse_reach.check_reach`);
   with every interval started at its sample instead: the step ratio profiled and the
   sinusoidal sway taken off, where asked (:func:`fit_sampled`);
3. the held-out fit quality, by trial
   (:func:`~bayes_modirl.inference.sparse_heldout.heldout_by_trial`);
4. the posterior: draws from the Laplace approximation at the estimate (or at the
   posterior mode, :func:`laplace`), NUTS, or the estimate alone (:func:`posterior`).

:func:`walker_datatree` stores the result as a DataTree
(:mod:`~bayes_modirl.inference.sparse_result`).
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from bayes_modirl.errors import FitError
from bayes_modirl.inference.latent import fit_latent_map
from bayes_modirl.inference.nuts_core import NutsSettings
from bayes_modirl.inference.optimise import FLOAT64_FTOL, StuckSearch
from bayes_modirl.inference.sparse_heldout import heldout_by_trial
from bayes_modirl.inference.sparse_profiles import (
    PILOT_NOISE_M,
    SPEED_RATIOS,
    SWAY_SIGMA,
    estimate_sway,
    gait_frequency,
    offset_mixture,
    profile,
    profile_speed,
    refit_speed,
    walk_along_body,
)
from bayes_modirl.inference.sparse_reach import check_reach
from bayes_modirl.inference.sparse_trial import (
    SparseTrial,
    SparseWorld,
    walker_arrays,
    with_radius,
)

if TYPE_CHECKING:
    import xarray as xr

    from bayes_modirl.inference.latent import LatentArrays
    from bayes_modirl.inference.tracking import TrackingArrays

__all__ = [
    "BOUNDARY_W",
    "SIGMA",
    "SPARSE_NUTS",
    "SparseSettings",
    "WalkerFit",
    "fit_hidden",
    "fit_sampled",
    "fit_walker",
    "laplace",
    "posterior",
    "walker_datatree",
]

#: Default spread (m) of a recorded position about the walker's: gait sway of 2-3 cm.
SIGMA = 0.035

#: A maximum-likelihood weight below this lies at the simplex's boundary: the Laplace
#: approximation is then taken at the posterior mode (:func:`laplace`).
BOUNDARY_W = 1e-3

Sigma = float | tuple[float, float] | None

#: NUTS's settings of a sparse fit by default: 2 chains of 500 warm-up and 500 draws.
SPARSE_NUTS = NutsSettings(warmup=500, draws=500, chains=2)


@dataclass(frozen=True)
class SparseSettings:
    """How a walker is fitted (see ``fit_sparse``).

    Attributes
    ----------
    method
        ``"laplace"``, ``"nuts"`` or ``"mle"``.
    sigma
        A fixed noise (m; ``(along, across)`` with every interval started at its sample),
        or ``None``: inferred.
    action_bias, alpha
        Whether to fit the action bias; the weights' Dirichlet concentration.
    sampler
        NUTS's settings (Laplace: ``draws × chains`` draws).
    seed, progress
        Seed of the draws; progress on stderr.
    estimate_offsets, estimate_steps
        Whether the lattice's offsets and the step counts are estimated (not given).
    sway
        With every interval started at its sample: take a sinusoidal sway off first.
    hidden
        The body and the gait hidden (``position="hidden"``).
    """

    method: str = "laplace"
    sigma: Sigma = None
    action_bias: bool = True
    alpha: float = 1.0
    sampler: NutsSettings = SPARSE_NUTS
    seed: int = 0
    progress: bool = False
    estimate_offsets: bool = True
    estimate_steps: bool = True
    sway: bool = False
    hidden: bool = True


class WalkerFit(NamedTuple):
    """One walker's fit: its trials as chosen, the final likelihood's arrays and estimate,
    the step ratio and gait found, what the fit noticed, the posterior's draws, and the
    held-out fit quality (:func:`~bayes_modirl.inference.sparse_heldout.heldout_by_trial`)."""

    trials: list[SparseTrial]
    arrays: Any
    estimate: dict[str, Any]
    step_ratio: float | None
    gait_hz: float | None
    notes: list[str]
    draws: dict[str, np.ndarray] | None
    diverging: np.ndarray | None
    heldout: dict[str, Any] | None = None


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr, flush=True)


def fit_hidden(
    trials: list[SparseTrial],
    world: SparseWorld,
    est: dict[str, Any],
    settings: SparseSettings,
) -> tuple[TrackingArrays, dict[str, Any], float | None, float, list[SparseTrial]]:
    """The fit with the body and the gait hidden (``position="hidden"``): the gait
    frequency and the walking speed (and with it the step counts) on the sequences walked
    between the recorded samples, the gait again at those counts; then twice, the body
    filtered, the sequences walked between its filtered positions and the estimate; after
    the first time, the lattice's offsets profiled again and the speed chosen again by
    refitted estimates.

    Returns
    -------
    arrays, estimate, step_ratio, gait_hz, trials
    """
    sigma, bias = settings.sigma, settings.action_bias
    est = {**est, "sigma": PILOT_NOISE_M if sigma is None else sigma}
    # the gait and the walking speed, on the sequences walked between the recorded samples
    gait_hz, arrays, trials = gait_frequency(trials, world, est)
    speed = smooth = None
    if settings.estimate_steps:
        smooth = sum(tr.path_steps for tr in trials) * world.step_length
        smooth /= sum(tr.duration for tr in trials)
        speeds = [smooth * r for r in SPEED_RATIOS]
        speed, trials = profile_speed(trials, world, est, gait_hz, speeds)
        gait_hz, arrays, trials = gait_frequency(trials, world, est)
    _say(settings.progress, f"  gait {gait_hz:.3f} Hz; the body filtered")
    # twice: the body filtered, the sequences walked between its positions, the estimate;
    # after the first, the speed again among its neighbours, each refitted
    for k in range(2):
        arrays, trials = walk_along_body(trials, world, arrays, est, gait_hz)
        est = fit_latent_map(arrays, bias=bias, sigma=sigma, start=est)
        if settings.estimate_offsets and k == 0:
            trials, _ = profile(
                trials, world, est, est["sigma"], offsets=True, steps=False, gait_hz=gait_hz
            )
            arrays = walker_arrays(trials, world, gait_hz)
            est = fit_latent_map(arrays, bias=bias, sigma=sigma, start=est)
        if speed is not None and k == 0:
            speed, arrays, est, trials = refit_speed(
                trials, world, est, gait_hz, speed, sigma=sigma, action_bias=bias
            )
    # the final fit: the decisions' states averaged over the body's uncertainty, and the
    # lattice's offsets summed over
    trials = [replace(tr, body_sd=tr.filtered_sd) for tr in trials]
    if settings.estimate_offsets:
        arrays, est, trials = offset_mixture(
            trials, world, est, gait_hz, sigma=sigma, action_bias=bias
        )
    else:
        arrays = walker_arrays(trials, world, gait_hz)
        est = fit_latent_map(arrays, bias=bias, sigma=sigma, start=est)
    ratio = None if speed is None else speed / smooth
    return arrays, est, ratio, gait_hz, trials


def fit_sampled(
    trials: list[SparseTrial],
    world: SparseWorld,
    est: dict[str, Any],
    settings: SparseSettings,
) -> tuple[LatentArrays, dict[str, Any], float | None, list[SparseTrial]]:
    """The fit with every interval started at its recorded sample (``position="sample"``):
    the sequences within a few spreads, the step ratio profiled there; with the sway, which
    depends on the count, estimated again at the new count and the offsets profiled again on
    the corrected samples.

    Returns
    -------
    arrays, estimate, step_ratio, trials
    """
    sigma, bias, sway = settings.sigma, settings.action_bias, settings.sway
    steps = settings.estimate_steps
    ratio = None
    rounds = (2 if sway else 1) if steps else (1 if sway or sigma != SIGMA else 0)
    for k in range(rounds):
        if sway:
            trials = [estimate_sway(tr, world, est) for tr in trials]
        trials = with_radius(
            trials, sigma if sigma is not None else est["sigma"] if k else SWAY_SIGMA
        )
        arrays = walker_arrays(trials, world)
        est = fit_latent_map(arrays, bias=bias, sigma=sigma, start=est)
        trials = with_radius(trials, est["sigma"])
        if steps:
            offsets = settings.estimate_offsets and sway
            trials, ratio = profile(trials, world, est, est["sigma"], offsets=offsets, steps=True)
            arrays = walker_arrays(trials, world)
            est = fit_latent_map(arrays, bias=bias, sigma=sigma, start=est)
    if not rounds:
        trials = with_radius(trials, SIGMA)
        arrays = walker_arrays(trials, world)
        est = fit_latent_map(arrays, bias=bias, sigma=SIGMA, start=est)
    return arrays, est, ratio, trials


def fit_walker(
    trials: list[SparseTrial], world: SparseWorld, settings: SparseSettings
) -> WalkerFit:
    """One walker's fit (see the module docstring).

    Raises
    ------
    FitError
        When the walker cannot be fitted: trials the world's actions do not explain
        (:class:`~bayes_modirl.inference.sparse_reach.UnexplainedTrials`), an optimiser
        that cannot leave its start, or no Laplace approximation anywhere.
    """
    s = settings
    _say(
        s.progress,
        f"subject {trials[0].subject}: {len(trials)} trials; candidate sequences"
        + (", the lattice's offsets" if s.estimate_offsets else "")
        + f" and the maximum-likelihood estimate ({s.method})",
    )
    # pilot: the sway absorbed by a wide emission, the lattice's offsets profiled
    arrays = walker_arrays(trials, world)
    est = fit_latent_map(arrays, bias=s.action_bias, sigma=SIGMA)
    for _ in range(2 if s.estimate_offsets else 0):
        trials, _ = profile(trials, world, est, SIGMA, offsets=True, steps=False)
        arrays = walker_arrays(trials, world)
        est = fit_latent_map(arrays, bias=s.action_bias, sigma=SIGMA, start=est)
    ratio = gait_hz = None
    notes: list[str] = []
    if s.hidden:
        arrays, est, ratio, gait_hz, trials = fit_hidden(trials, world, est, s)
        trials, notes = check_reach(trials, arrays, est, mixture=s.estimate_offsets)
    else:
        arrays, est, ratio, trials = fit_sampled(trials, world, est, s)
    if len(trials) > 1:
        _say(s.progress, f"  held-out trials: {len(trials)} folds")
    heldout = heldout_by_trial(trials, arrays, est, action_bias=s.action_bias, sigma=s.sigma)
    draws = diverging = None
    if s.method != "mle":
        draws, diverging = posterior(arrays, est, len(world.modules), s, notes)
    return WalkerFit(trials, arrays, est, ratio, gait_hz, notes, draws, diverging, heldout)


def posterior(
    arrays: LatentArrays | TrackingArrays,
    est: dict[str, Any],
    n_modules: int,
    settings: SparseSettings,
    notes: list[str],
) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """The posterior's draws, each (chains, draws, ...): NUTS (with its divergent
    transitions, (chains, draws)), or draws from the Laplace approximation at ``est`` as
    one chain (and ``None``).

    Where the Laplace approximation at ``est`` does not exist or would mislead (see
    :func:`laplace`), it is taken at the posterior mode in the unconstrained coordinates
    instead, said in ``notes``."""
    from bayes_modirl.inference.latent import sample_latent
    from bayes_modirl.inference.model import ACTION_BIAS_SCALE

    s = settings
    names = ("w", "eta", "action_bias", "sigma")
    if s.method == "laplace":
        found = laplace(arrays, est, s, notes)
        return {k: np.asarray(v)[None] for k, v in found.items() if k in names}, None
    values, stats = sample_latent(
        arrays,
        np.full(n_modules, s.alpha),
        settings=s.sampler,
        seed=s.seed,
        bias_scale=ACTION_BIAS_SCALE if s.action_bias else None,
        sigma=s.sigma,
        progress=s.progress,
    )
    return {k: v for k, v in values.items() if k in names}, stats["diverging"]


def laplace(
    arrays: LatentArrays | TrackingArrays,
    est: dict[str, Any],
    settings: SparseSettings,
    notes: list[str],
) -> dict[str, np.ndarray]:
    """``draws × chains`` Laplace draws at the maximum-likelihood estimate, or, where its
    Hessian is not positive definite or a weight lies at the simplex's boundary (below
    :data:`BOUNDARY_W`, where a normal in the weights' log-ratios spreads over the whole
    simplex), at the posterior mode in unconstrained coordinates (said in ``notes``);
    :class:`FitError` when neither exists."""
    from bayes_modirl.inference.latent import laplace_draws

    s = settings
    draws = s.sampler.draws * s.sampler.chains
    kw = {"bias": s.action_bias, "sigma": s.sigma, "draws": draws, "seed": s.seed}
    # the centre to SciPy's own tolerance: the stages before stop at float32's resolution
    # of the value, where a flat direction's curvature can still come out negative
    fit = {"bias": s.action_bias, "sigma": s.sigma, "ftol": FLOAT64_FTOL}
    with contextlib.suppress(StuckSearch):  # no step left to take: the centre as found
        est = fit_latent_map(arrays, start=est, **fit)
    if np.min(est["w"]) < BOUNDARY_W:
        first = f"a weight at the simplex's boundary (below {BOUNDARY_W:g})"
    else:
        try:
            return laplace_draws(arrays, est, **kw)
        except FitError as e:
            first = str(e)
    prior = np.full(len(est["w"]), s.alpha)
    mode = fit_latent_map(arrays, start=est, alpha=prior, **fit)
    try:
        found = laplace_draws(arrays, mode, **kw)
    except FitError as second:
        raise FitError(f"{first}; {second}: try method='nuts'") from None
    w = ", ".join(f"{v:.3g}" for v in est["w"])
    notes.append(
        f"no Laplace approximation at the maximum-likelihood estimate (weights {w}): "
        f"{first}; it is taken at the posterior mode in unconstrained coordinates instead "
        "(priors included)"
    )
    return found


def walker_datatree(fit: WalkerFit, world: SparseWorld, settings: SparseSettings) -> xr.DataTree:
    """The walker's DataTree (:func:`~bayes_modirl.inference.sparse_result.sparse_datatree`)
    with its sparse fields: the model steps, intervals, noise, log likelihood at the
    estimate, step ratio, walking speed, position model, gait and each trial's choices."""
    from bayes_modirl.inference.sparse_result import sparse_datatree, sparse_quality

    trials, est = fit.trials, fit.estimate
    steps = sum(tr.n_steps for tr in trials)
    fields: dict[str, Any] = {
        "n_steps": steps,
        "n_intervals": sum(len(tr.t) - 1 for tr in trials),
        "sigma": {"mean": est["sigma"] if settings.sigma is None else settings.sigma},
        "log_likelihood": est["log_likelihood"],
        "step_ratio": fit.step_ratio,
        "speed_m_s": steps * world.step_length / sum(tr.duration for tr in trials),
        "position": "hidden" if settings.hidden else "sample",
        "gait_hz": fit.gait_hz,
        "trials": [
            {
                "trial": tr.trial,
                "n_steps": tr.n_steps,
                "offset_deg": float(np.rad2deg(tr.offset)),
                "offsets_deg": [float(np.rad2deg(o)) for o in tr.mixture] or None,
                "offset_probability": list(tr.mixture_probability) or None,
                "sway_m": None if tr.sway is None else tr.sway[0],
                "sway_hz": None if tr.sway is None else tr.sway[1],
                "unreached": tr.unreached,
            }
            for tr in trials
        ],
    }
    counted = sum(int((~tr.skipped).sum()) for tr in trials)
    return sparse_datatree(
        method=settings.method,
        modules=tuple(world.modules),
        estimate=est,
        draws=fit.draws,
        diverging=fit.diverging,
        fields=fields,
        quality={**sparse_quality(fit.arrays, est, counted), "heldout": fit.heldout},
        notes=fit.notes,
        attrs={"alpha": settings.alpha, "seed": settings.seed, "action_bias": settings.action_bias},
    )
