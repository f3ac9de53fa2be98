"""The sparse estimator's nuisance parameters, each chosen by likelihood at an estimate.

A walker's lattice offsets and step counts (:func:`profile`), its walking speed
(:func:`profile_speed`, :func:`refit_speed`), its gait frequency (:func:`gait_frequency`),
a trial's sinusoidal sway (:func:`estimate_sway`), the body filtered between the samples
(:func:`walk_along_body`) and the offsets summed over in the final fit
(:func:`offset_mixture`). Each takes the walker's immutable trials
(:class:`~bayes_modirl.inference.sparse_trial.SparseTrial`) and returns new ones with its
choice made; :mod:`~bayes_modirl.inference.sparse_fit` calls them in order.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from bayes_modirl.errors import FitError, InputError
from bayes_modirl.inference.sparse_trial import (
    RADIUS_SIGMAS,
    SparseTrial,
    SparseWorld,
    walker_arrays,
)

if TYPE_CHECKING:
    from bayes_modirl.inference.tracking import TrackingArrays

__all__ = [
    "BODY_KEEP",
    "BODY_RADIUS_M",
    "FIRST_RADIUS_M",
    "GAIT_GRID_HZ",
    "MIX_MAX",
    "MIX_NATS",
    "N_OFFSETS",
    "PILOT_NOISE_M",
    "SPEED_RATIOS",
    "SPEED_STEPS",
    "STEP_RATIOS",
    "SWAY_BAND_HZ",
    "SWAY_GRID_HZ",
    "SWAY_MAX_M",
    "SWAY_SIGMA",
    "estimate_sway",
    "gait_frequency",
    "offset_mixture",
    "profile",
    "profile_speed",
    "refit_speed",
    "walk_along_body",
    "walk_from_samples",
]

#: Lattice offsets tried per trial (evenly over one unit of turn).
N_OFFSETS = 12

#: Ratios of a walker's model steps to its smoothed paths' length in steps, tried for all
#: of its trials together (one walking speed): the smoothed path misses the zigzag of the
#: walker's turns between samples and is short by 2-3 % for the simulated walkers.
STEP_RATIOS = tuple(np.round(np.arange(0.98, 1.061, 0.01), 2))

#: With the body hidden: the walker's speed, one for all its trials (each trial's model
#: steps are its duration times the speed over the step length), tried at these ratios to
#: the speed of its smoothed paths at a pilot estimate; then the speeds that give each
#: trial up to :data:`SPEED_STEPS` steps more or fewer, each with its estimate refitted.
SPEED_RATIOS = tuple(np.round(np.arange(0.98, 1.0601, 0.005), 3))
SPEED_STEPS = 2

#: Frequencies (Hz) searched for the gait sway (below 0.45 × the sampling rate), the
#: grid's step, and the largest amplitude (m) on the sine and cosine axes of its grid.
SWAY_BAND_HZ = (0.5, 2.5)
SWAY_GRID_HZ = 0.01
SWAY_MAX_M = 0.04

#: Emission spread (m) while the sway is searched.
SWAY_SIGMA = 0.01

#: With the body and the gait hidden (``position="hidden"``): the step (Hz) of the grid of
#: gait frequencies searched (in :data:`SWAY_BAND_HZ`, one for all of a walker's trials),
#: the tracker noise (m) assumed while it is searched and the body first filtered, and
#: the sequences kept: within :data:`FIRST_RADIUS_M` of the recorded samples (at least 24
#: per start heading) for that first pass, then within :data:`BODY_RADIUS_M` of the
#: filtered body (at least :data:`BODY_KEEP`).
GAIT_GRID_HZ = 0.02
PILOT_NOISE_M = 0.005
FIRST_RADIUS_M = 0.10
BODY_RADIUS_M = 0.05
BODY_KEEP = 4

#: With the body hidden and the offsets estimated: each trial's lattice offset is summed
#: over (a uniform prior on the grid of :data:`N_OFFSETS`) in the final fit, over the
#: offsets within :data:`MIX_NATS` of the most likely at the estimate (at most
#: :data:`MIX_MAX`; the others add less than e⁻⁸ each).
MIX_NATS = 8.0
MIX_MAX = 4


def _log_likelihood(
    trials: list[SparseTrial],
    world: SparseWorld,
    est: dict[str, Any],
    sigma: float | tuple[float, float] | list[float],
    gait_hz: float | None,
) -> float:
    from bayes_modirl.inference.latent import log_likelihood_at

    arrays = walker_arrays(trials, world, gait_hz)
    return log_likelihood_at(arrays, est["w"], est["eta"], est.get("action_bias"), sigma)


def profile(
    trials: list[SparseTrial],
    world: SparseWorld,
    est: dict[str, Any],
    sigma: float | tuple[float, float] | list[float],
    *,
    offsets: bool,
    steps: bool,
    gait_hz: float | None = None,
) -> tuple[list[SparseTrial], float | None]:
    """Each trial's lattice offset (the best of :data:`N_OFFSETS`, with the log likelihood
    of every one in its ``offset_ll``) and then the walker's step ratio (the best of
    :data:`STEP_RATIOS`, for all trials together), by likelihood at ``est``.

    Returns
    -------
    trials : list of SparseTrial
    ratio : float or None
        The step ratio (``None`` when not profiled).
    """
    if offsets:
        grid = [float(g) for g in np.arange(N_OFFSETS) * world.lattice_unit / N_OFFSETS]
        chosen = []
        for tr in trials:
            values = {
                g: _log_likelihood([replace(tr, offset=g)], world, est, sigma, gait_hz)
                for g in grid
            }
            chosen.append(replace(tr, offset=max(values, key=values.get), offset_ll=values))
        trials = chosen
    if not steps:
        return trials, None
    totals = [
        sum(_log_likelihood([tr.with_step_ratio(r)], world, est, sigma, gait_hz) for tr in trials)
        for r in STEP_RATIOS
    ]
    ratio = STEP_RATIOS[int(np.argmax(totals))]
    return [tr.with_step_ratio(ratio) for tr in trials], float(ratio)


def estimate_sway(trial: SparseTrial, world: SparseWorld, est: dict[str, Any]) -> SparseTrial:
    """One trial's gait sway fitted at the estimate ``est`` and taken off its samples.

    The sway is ``s(t) = a sin 2πft + b cos 2πft`` along the path's normal: it moves the
    sample at ``t`` by ``s(t)`` sideways, and so every interval's end relative to its start by
    ``s(t_{j+1}) n_{j+1} − s(t_j) n_j``. The likelihood (σ = :data:`SWAY_SIGMA`) is
    profiled over ``f`` on a grid of :data:`SWAY_GRID_HZ` in :data:`SWAY_BAND_HZ` and over
    ``(a, b)`` on a 5 × 5 grid of ±:data:`SWAY_MAX_M`, then refined by L-BFGS.

    Returns
    -------
    SparseTrial
        With ``xy`` the recorded samples less the sway, and ``sway`` its amplitude
        ``√(a² + b²)`` (m) and frequency ``f`` (Hz).
    """
    import jax.numpy as jnp

    from bayes_modirl.inference.latent import (
        device_arrays,
        latent_arrays,
        sway_on_grid,
        sway_value_and_grad,
    )
    from bayes_modirl.inference.optimise import lbfgs

    trial = replace(trial, xy=trial.raw_xy, radius=RADIUS_SIGMAS * SWAY_SIGMA)
    c = world.candidates(trial)
    bias = est.get("action_bias")
    args = (
        device_arrays(latent_arrays([c], world.features)),
        jnp.asarray(c.times, jnp.float32),
        jnp.asarray(c.normal, jnp.float32),
        jnp.asarray(est["w"], jnp.float32),
        jnp.float32(est["eta"]),
        None if bias is None else jnp.asarray(bias, jnp.float32),
    )
    rate = (len(c.times) - 1) / float(c.times[-1])
    freqs = np.arange(SWAY_BAND_HZ[0], min(SWAY_BAND_HZ[1], 0.45 * rate), SWAY_GRID_HZ)
    axis = np.linspace(-SWAY_MAX_M, SWAY_MAX_M, 5)
    a_grid, b_grid = (g.ravel() for g in np.meshgrid(axis, axis))
    best, x_best = -np.inf, np.zeros(3)
    for f in freqs:
        x = np.stack([a_grid, b_grid, np.full_like(a_grid, f)], axis=1).astype(np.float32)
        v = np.asarray(sway_on_grid(jnp.asarray(x), *args, sigma=SWAY_SIGMA))
        i = int(np.argmax(v))
        if v[i] > best:
            best, x_best = float(v[i]), x[i].astype(float)

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        v, g = sway_value_and_grad(jnp.asarray(x, jnp.float32), *args, sigma=SWAY_SIGMA)
        return float(v), np.asarray(g, float)

    res = lbfgs(objective, x_best)
    a, b, f = res.x if np.isfinite(res.fun) and -res.fun >= best else x_best
    phase = 2 * np.pi * f * c.times
    xy = trial.raw_xy - (a * np.sin(phase) + b * np.cos(phase))[:, None] * c.normal
    return replace(trial, xy=xy, sway=(float(np.hypot(a, b)), float(f)))


def walk_from_samples(trials: list[SparseTrial]) -> list[SparseTrial]:
    """The trials' candidates walked between their recorded samples again (the first pass
    with the body hidden: within :data:`FIRST_RADIUS_M`, at least 24 per start heading)."""
    return [replace(tr, xy=tr.raw_xy, radius=FIRST_RADIUS_M, keep=24) for tr in trials]


def gait_frequency(
    trials: list[SparseTrial], world: SparseWorld, est: dict[str, Any]
) -> tuple[float, TrackingArrays, list[SparseTrial]]:
    """The walker's gait frequency (Hz) by likelihood at ``est``, the body and gait hidden.

    A profile over a grid of :data:`GAIT_GRID_HZ` in :data:`SWAY_BAND_HZ` (below 0.45 × the
    sampling rate), the tracker noise at :data:`PILOT_NOISE_M`, refined between the best
    point's neighbours; one frequency for all the trials, walked from the recorded samples.

    Returns
    -------
    frequency : float
    arrays : TrackingArrays
        The trials' arrays at that frequency.
    trials : list of SparseTrial
        Walked from their recorded samples (:func:`walk_from_samples`).
    """
    from scipy.optimize import minimize_scalar

    from bayes_modirl.inference.latent import device_arrays, log_likelihood_at

    trials = walk_from_samples(trials)
    arrays = device_arrays(walker_arrays(trials, world, gait_hz=1.0))
    bias = est.get("action_bias")

    def ll(f: float) -> float:
        at = replace(arrays, frequency=np.float32(f))
        return log_likelihood_at(at, est["w"], est["eta"], bias, PILOT_NOISE_M)

    rate = min((len(tr.t) - 1) / tr.duration for tr in trials)
    freqs = np.arange(SWAY_BAND_HZ[0], min(SWAY_BAND_HZ[1], 0.45 * rate), GAIT_GRID_HZ)
    if not len(freqs):
        raise InputError(
            f"the recording samples at {rate:.2g} Hz: too slowly to see a gait of "
            f"{SWAY_BAND_HZ[0]} Hz or more; use position='sample'"
        )
    values = [ll(f) for f in freqs]
    best = float(freqs[int(np.argmax(values))])
    res = minimize_scalar(
        lambda f: -ll(f),
        bounds=(best - GAIT_GRID_HZ, best + GAIT_GRID_HZ),
        method="bounded",
        options={"xatol": 1e-3},
    )
    frequency = float(res.x) if np.isfinite(res.fun) and -res.fun >= max(values) else best
    return frequency, replace(arrays, frequency=np.float32(frequency)), trials


def profile_speed(
    trials: list[SparseTrial],
    world: SparseWorld,
    est: dict[str, Any],
    gait_hz: float,
    speeds: list[float],
) -> tuple[float, list[SparseTrial]]:
    """The most likely of ``speeds`` (m/s), one for all the trials, at ``est`` (the
    sequences walked between their current samples), and the trials at its counts."""
    values = []
    for v in speeds:
        at = [tr.with_speed(v, world.step_length) for tr in trials]
        values.append(_log_likelihood(at, world, est, PILOT_NOISE_M, gait_hz))
    best = float(speeds[int(np.argmax(values))])
    return best, [tr.with_speed(best, world.step_length) for tr in trials]


def walk_along_body(
    trials: list[SparseTrial],
    world: SparseWorld,
    arrays: TrackingArrays,
    est: dict[str, Any],
    gait_hz: float,
) -> tuple[TrackingArrays, list[SparseTrial]]:
    """Filter the body at ``est`` (``arrays`` walked between the trials' current ``xy``),
    take its positions as the trials' ``xy`` (within :data:`BODY_RADIUS_M`, at least
    :data:`BODY_KEEP` per start heading) and its sd as their ``filtered_sd``; return the
    arrays walked between them, and those trials."""
    from bayes_modirl.inference.tracking import filtered_body

    body, sd = filtered_body(arrays, [tr.xy for tr in trials], est, est["sigma"])
    trials = [
        replace(tr, xy=xy, radius=BODY_RADIUS_M, keep=BODY_KEEP, filtered_sd=s)
        for tr, xy, s in zip(trials, body, sd, strict=True)
    ]
    return walker_arrays(trials, world, gait_hz), trials


def refit_speed(
    trials: list[SparseTrial],
    world: SparseWorld,
    est: dict[str, Any],
    gait_hz: float,
    speed: float,
    *,
    sigma: float | None,
    action_bias: bool,
) -> tuple[float, TrackingArrays, dict[str, Any], list[SparseTrial]]:
    """The most likely of the speeds that give each trial up to :data:`SPEED_STEPS` steps
    more or fewer than ``speed``, each with the body filtered again from the recorded
    samples and the estimate refitted there (a profile at fixed parameters is not sharp
    enough: a step too few per trial moved the weights by 0.1). A speed at which the
    optimiser cannot leave its start (no interval reached, say) is passed over; when every
    one is, its :class:`~bayes_modirl.errors.FitError` is raised.

    Returns
    -------
    speed : float
    arrays : TrackingArrays
    estimate : dict
    trials : list of SparseTrial
        At that speed's counts, walked along its filtered body, with that filter's sd.
    """
    from bayes_modirl.inference.latent import fit_latent_map

    steps = np.mean([tr.n_steps for tr in trials])
    best: tuple | None = None
    failed: FitError | None = None
    for k in range(-SPEED_STEPS, SPEED_STEPS + 1):
        v = speed * (1 + k / steps)
        walked = walk_from_samples([tr.with_speed(v, world.step_length) for tr in trials])
        arrays, walked = walk_along_body(
            walked, world, walker_arrays(walked, world, gait_hz), est, gait_hz
        )
        try:
            fitted = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
        except FitError as e:  # no estimate at this speed (say, no interval reached)
            failed = e
            continue
        if best is None or fitted["log_likelihood"] > best[2]["log_likelihood"]:
            best = (v, arrays, fitted, walked)
    if best is None:
        raise failed
    return best


def offset_mixture(
    trials: list[SparseTrial],
    world: SparseWorld,
    est: dict[str, Any],
    gait_hz: float,
    *,
    sigma: float | None,
    action_bias: bool,
) -> tuple[TrackingArrays, dict[str, Any], list[SparseTrial]]:
    """The lattice's offsets profiled at ``est`` along the current body, each trial's
    likely ones (:data:`MIX_NATS`, :data:`MIX_MAX`) summed over, and the estimate refitted
    on that mixture.

    Returns
    -------
    arrays : TrackingArrays
    estimate : dict
    trials : list of SparseTrial
        With their ``mixture``, ``mixture_probability`` (the offsets' posterior
        probabilities at the estimate) and the most probable as ``offset``.
    """
    from bayes_modirl.inference.latent import fit_latent_map
    from bayes_modirl.inference.tracking import set_log_likelihoods

    trials, _ = profile(
        trials, world, est, est["sigma"], offsets=True, steps=False, gait_hz=gait_hz
    )
    mixed = []
    for tr in trials:
        best = tr.offset_ll[tr.offset]
        near = [o for o, v in tr.offset_ll.items() if v >= best - MIX_NATS]
        mixed.append(
            replace(tr, mixture=tuple(sorted(near, key=lambda o: -tr.offset_ll[o])[:MIX_MAX]))
        )
    arrays = walker_arrays(mixed, world, gait_hz, mixture=True)
    est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
    ell = iter(set_log_likelihoods(arrays, est, est["sigma"]))
    out = []
    for tr in mixed:
        v = np.array([next(ell) for _ in tr.mixture])
        p = np.exp(v - v.max())
        p = p / p.sum()
        out.append(
            replace(
                tr,
                mixture_probability=tuple(p.tolist()),
                offset=tr.mixture[int(np.argmax(p))],
            )
        )
    return arrays, est, out
