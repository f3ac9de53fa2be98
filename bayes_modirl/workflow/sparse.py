"""Fitting sparse recordings without encoding them: the decisions between samples summed out.

:func:`fit_sparse` takes raw trajectories and layouts (tables or CSV paths) of recordings
that sample less often than the walker steps (a few Hz), and fits the module weights, η and
optionally the action bias with the likelihood of :mod:`bayes_modirl.inference.latent`,
which sums over the actions between two samples instead of inventing them
(``docs/real_recordings.md``, "Sparse recordings").

Per trial, the model's steps are equal in time from the first sample to the last, as many
as a ratio times the smoothed path's length in steps
(:func:`~bayes_modirl.world.kinematics.path_steps`): one ratio per walker, the most likely
of :data:`STEP_RATIOS` (``profile_steps``, the default), or 1, or counts given
(``n_steps``). The heading lattice's offset is estimated by maximum likelihood (a profile
over :data:`N_OFFSETS` offsets at a pilot estimate, twice). The likelihood sums over every
sequence that ends within :data:`RADIUS_SIGMAS` spreads of the next sample. The emission's
spread ``sigma`` is fixed by default (:data:`SIGMA`, 3.5 cm: it holds the head's gait
sway), or given along and across the path. With ``sigma`` inferred instead, the free
decisions explain the sway by extra turns (``sigma`` comes out near 1 cm) and the weights
are biased. ``sway=True`` estimates each trial's sway, a sinusoid along the path's normal,
by maximum likelihood (:func:`estimate_sway`) and takes it off the samples; ``sigma`` can
then be inferred.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.encode import layouts_from_table
from bayes_modirl.workflow.io import read_layout, read_trajectories
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.kinematics import path_steps, usable_times
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.sparse import Candidates, candidate_sequences, lattice_unit

if TYPE_CHECKING:
    from bayes_modirl.inference.latent import LatentArrays

__all__ = [
    "N_OFFSETS",
    "SIGMA",
    "STEP_RATIOS",
    "SparseTrial",
    "estimate_sway",
    "fit_sparse",
    "sparse_trials",
    "summary_table",
]

#: Default spread (m) of a recorded position about the walker's: gait sway of 2-3 cm.
SIGMA = 0.035

#: Lattice offsets tried per trial (evenly over one unit of turn).
N_OFFSETS = 12

#: The emission's spreads within which every sequence's end is kept (and at least the
#: 24 nearest per start heading). The likelihood converges with it: on a 3.3 Hz recording
#: of 1200 steps (σ = 3.5 cm) it rises by 97 nats from 24 sequences kept to 72, by 16
#: more to 150 and by 2 more to 300, and too few favour too few steps
#: (docs/real_recordings.md).
RADIUS_SIGMAS = 4.0

#: Ratios of a walker's model steps to its smoothed paths' length in steps, tried for all
#: of its trials together (one walking speed): the smoothed path misses the zigzag of the
#: walker's turns between samples and is short by 2-3 % for the simulated walkers.
STEP_RATIOS = tuple(np.round(np.arange(0.98, 1.061, 0.01), 2))

#: Frequencies (Hz) searched for the gait sway (below 0.45 × the sampling rate), the
#: grid's step, and the largest amplitude (m) on the sine and cosine axes of its grid.
SWAY_BAND_HZ = (0.5, 2.5)
SWAY_GRID_HZ = 0.01
SWAY_MAX_M = 0.04

#: Emission spread (m) while the sway is searched.
SWAY_SIGMA = 0.01

CI_PROB = 0.94


class SparseTrial:
    """One trial's samples and layout, with its step count and lattice offset."""

    def __init__(
        self, subject: str, trial: str, t: np.ndarray, xy: np.ndarray, layout: Any, cfg: WorldConfig
    ) -> None:
        self.subject, self.trial, self.t, self.xy, self.layout = subject, trial, t, xy, layout
        self.path_steps = path_steps(t, xy, cfg.step_length)
        self.n_steps = max(round(self.path_steps), 2)
        self.offset = 0.0
        self.radius = 0.0
        self.raw_xy = xy
        self.sway: tuple[float, float] | None = None

    def set_step_ratio(self, ratio: float) -> None:
        """Take ``ratio`` × the smoothed path's length in steps as the step count."""
        self.n_steps = max(round(ratio * self.path_steps), 2)

    def candidates(self, cfg: WorldConfig) -> Candidates:
        """The trial's candidate sequences at its step count, lattice offset and radius."""
        return candidate_sequences(
            self.t, self.xy, self.layout, cfg, self.n_steps, self.offset, radius=self.radius
        )


def sparse_trials(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    cfg: WorldConfig,
) -> list[SparseTrial]:
    """The trials of a recording, validated, in file order.

    Raises
    ------
    InputError
        A trial without usable sample times, or without a layout.
    """
    where = str(trajectories) if not isinstance(trajectories, pd.DataFrame) else "trajectories"
    traj = (
        trajectories if isinstance(trajectories, pd.DataFrame) else read_trajectories(trajectories)
    )
    lay = layout if isinstance(layout, pd.DataFrame) else read_layout(layout)
    layouts = layouts_from_table(lay, "layout", cfg)
    per_subject = "subject" in lay.columns
    trials = []
    for (subject, trial), g in traj.groupby(["subject", "trial"], sort=False):
        g = g.dropna(subset=["x", "y"])
        name = f"{where}: subject {subject}, trial {trial}"
        t = g["t"].to_numpy(float) if "t" in g.columns else None
        if not usable_times(t):
            raise InputError(f"{name}: sparse fitting needs a 't' column of increasing times")
        key = (str(subject), str(trial)) if per_subject else (str(trial),)
        match = [k for k in layouts if tuple(map(str, k)) == key]
        if not match:
            raise InputError(f"layout: no layout for subject {subject}, trial {trial}")
        trials.append(
            SparseTrial(
                str(subject), str(trial), t, g[["x", "y"]].to_numpy(float), layouts[match[0]], cfg
            )
        )
    if not trials:
        raise InputError(f"{where}: no trials")
    return trials


def _arrays(trials: list[SparseTrial], cfg: WorldConfig, q: QTables) -> LatentArrays:
    from bayes_modirl.inference.latent import latent_arrays

    return latent_arrays([tr.candidates(cfg) for tr in trials], q.features)


def _set_radius(trials: list[SparseTrial], sigma: float | tuple[float, float]) -> None:
    for tr in trials:
        tr.radius = RADIUS_SIGMAS * float(np.max(sigma))


def _profile(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    est: dict[str, Any],
    sigma: float | tuple[float, float],
    *,
    offsets: bool,
    steps: bool,
) -> float | None:
    """Set each trial's lattice offset (to the best of :data:`N_OFFSETS`) and then the
    walker's step ratio (the best of :data:`STEP_RATIOS`, for all trials together) by
    likelihood at ``est``; return that ratio (``None`` when not profiled)."""
    from bayes_modirl.inference.latent import latent_arrays, log_likelihood_at

    bias = est.get("action_bias")

    def ll(tr: SparseTrial) -> float:
        arrays = latent_arrays([tr.candidates(cfg)], q.features)
        return log_likelihood_at(arrays, est["w"], est["eta"], bias, sigma)

    if offsets:
        unit, _ = lattice_unit(cfg)
        grid = [float(g) for g in np.arange(N_OFFSETS) * unit / N_OFFSETS]
        for tr in trials:
            values = []
            for g in grid:
                tr.offset = g
                values.append(ll(tr))
            tr.offset = grid[int(np.argmax(values))]
    if not steps:
        return None
    totals = []
    for r in STEP_RATIOS:
        for tr in trials:
            tr.set_step_ratio(r)
        totals.append(sum(ll(tr) for tr in trials))
    ratio = STEP_RATIOS[int(np.argmax(totals))]
    for tr in trials:
        tr.set_step_ratio(ratio)
    return float(ratio)


def estimate_sway(
    trial: SparseTrial, cfg: WorldConfig, q: QTables, est: dict[str, Any]
) -> tuple[float, float]:
    """Fit one trial's gait sway at the estimate ``est`` and take it off its samples.

    The sway is ``s(t) = a sin 2πft + b cos 2πft`` along the path's normal: it moves the
    sample at ``t`` by ``s(t)`` sideways, and so every interval's end relative to its start by
    ``s(t_{j+1}) n_{j+1} − s(t_j) n_j``. The likelihood (σ = :data:`SWAY_SIGMA`) is
    profiled over ``f`` on a grid of :data:`SWAY_GRID_HZ` in :data:`SWAY_BAND_HZ` and over
    ``(a, b)`` on a 5 × 5 grid of ±:data:`SWAY_MAX_M`, then refined by L-BFGS.

    Returns
    -------
    amplitude : float
        ``√(a² + b²)`` (m).
    frequency : float
        ``f`` (Hz).
    """
    import jax.numpy as jnp
    from scipy.optimize import minimize

    from bayes_modirl.inference.latent import (
        device_arrays,
        latent_arrays,
        sway_on_grid,
        sway_value_and_grad,
    )

    trial.xy = trial.raw_xy
    _set_radius([trial], SWAY_SIGMA)
    c = trial.candidates(cfg)
    bias = est.get("action_bias")
    args = (
        device_arrays(latent_arrays([c], q.features)),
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

    res = minimize(objective, x_best, jac=True, method="L-BFGS-B")
    a, b, f = res.x if np.isfinite(res.fun) and -res.fun >= best else x_best
    phase = 2 * np.pi * f * c.times
    trial.xy = trial.raw_xy - (a * np.sin(phase) + b * np.cos(phase))[:, None] * c.normal
    trial.sway = (float(np.hypot(a, b)), float(f))
    return trial.sway


def fit_sparse(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    *,
    method: str = "nuts",
    world: WorldConfig | None = None,
    qtables: QTables | None = None,
    sigma: float | tuple[float, float] | None = SIGMA,
    sway: bool = False,
    action_bias: bool = True,
    alpha: float = 1.0,
    draws: int = 500,
    warmup: int = 500,
    chains: int = 2,
    seed: int = 0,
    progress: bool = False,
    offsets: list[float] | None = None,
    n_steps: list[int] | None = None,
    profile_steps: bool = True,
) -> dict[str, Any]:
    """Fit sparse recordings, one fit per subject, with the decisions between samples summed out.

    Parameters
    ----------
    trajectories, layout
        Tables (or CSV paths) in the package's formats; ``trajectories`` needs ``t``. Each
        subject's trials are fitted together.
    method
        ``"nuts"`` (posterior) or ``"mle"`` (maximum likelihood).
    world, qtables
        World configuration and its unit Q-tables (default: the package's world).
    sigma
        Spread (m) of a recorded position about the walker's (default :data:`SIGMA`,
        3.5 cm: a head tracker's gait sway and noise), or ``(along, across)`` the path;
        ``None``: an isotropic one inferred (LogNormal prior around 2 cm).
    sway
        Estimate each trial's gait sway by maximum likelihood (:func:`estimate_sway`) and
        take it off the samples first (again at the profiled step count); then give a
        smaller ``sigma`` or ``None``. Measured on simulated head-tracker recordings, it
        brings η nearer the truth but gives intervals that are too narrow
        (docs/real_recordings.md), so it is off by default.
    action_bias
        Whether to fit intrinsic action preferences (zero-sum normal, scale 1 nat).
    alpha
        Dirichlet concentration of the weights' prior.
    draws, warmup, chains, seed, progress
        NUTS settings.
    offsets
        The heading lattice's offset (rad) of every trial in file order, when known (a
        simulated walker's initial heading); ``None``: estimated.
    n_steps
        The model steps of every trial in file order, when known (a simulated walk's);
        ``None``: a ratio times the smoothed path's length in steps (see
        ``profile_steps``). The weights are sensitive to it (docs/real_recordings.md).
    profile_steps
        Choose that ratio, one for all of a walker's trials (its walking speed), as the
        most likely of :data:`STEP_RATIOS` at the maximum-likelihood estimate (twice,
        with the offsets; default). ``False``: 1, as many steps as the smoothed path
        has step lengths, which is 2-3 % short for the simulated walkers.

    Returns
    -------
    dict
        ``method``, ``modules``, ``sigma`` and ``fits``, one per subject: ``subject``,
        ``n_steps``, ``n_intervals``, ``weights`` (``mean``, ``sd``, ``hdi_low``,
        ``hdi_high``, the 94 % HDI; the point estimate's ``mean`` only for ``"mle"``),
        ``eta``, ``action_bias`` (or ``None``), ``diagnostics`` (NUTS; else ``None``),
        ``step_ratio`` (profiled; else ``None``), ``trials`` (``trial``, ``n_steps``, the
        lattice's ``offset_deg`` and the sway found), ``seconds``.
    """
    if method not in ("nuts", "mle"):
        raise InputError(f"method must be 'nuts' or 'mle', got {method!r}")
    cfg = world or WorldConfig()
    q = qtables or load_qtables(cfg)
    trials = sparse_trials(trajectories, layout, cfg)
    if offsets is not None:
        if len(offsets) != len(trials):
            raise InputError(f"offsets: {len(offsets)} given for {len(trials)} trials")
        for tr, off in zip(trials, offsets, strict=True):
            tr.offset = float(off)
    if n_steps is not None:
        if len(n_steps) != len(trials):
            raise InputError(f"n_steps: {len(n_steps)} given for {len(trials)} trials")
        for tr, n in zip(trials, n_steps, strict=True):
            tr.n_steps = int(n)
    subjects = list(dict.fromkeys(tr.subject for tr in trials))
    settings = {
        "method": method,
        "sigma": sigma,
        "action_bias": action_bias,
        "alpha": alpha,
        "draws": draws,
        "warmup": warmup,
        "chains": chains,
        "seed": seed,
        "progress": progress,
        "estimate_offsets": offsets is None,
        "estimate_steps": profile_steps and n_steps is None,
        "sway": sway,
    }
    fits = [
        _fit_walker([tr for tr in trials if tr.subject == s], cfg, q, **settings) for s in subjects
    ]
    return {"method": method, "modules": list(cfg.module_names), "sigma": sigma, "fits": fits}


def _fit_walker(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    *,
    method: str,
    sigma: float | tuple[float, float] | None,
    action_bias: bool,
    alpha: float,
    draws: int,
    warmup: int,
    chains: int,
    seed: int,
    progress: bool,
    estimate_offsets: bool,
    estimate_steps: bool,
    sway: bool,
) -> dict[str, Any]:
    """One subject's fit (see :func:`fit_sparse`)."""
    from bayes_modirl.inference.latent import fit_latent_map

    start = time.perf_counter()
    if progress:
        print(
            f"subject {trials[0].subject}: {len(trials)} trials; candidate sequences"
            + (", the lattice's offsets" if estimate_offsets else "")
            + f" and the maximum-likelihood estimate ({method})",
            file=sys.stderr,
            flush=True,
        )
    # pilot: the sway absorbed by a wide emission, the lattice's offsets profiled
    arrays = _arrays(trials, cfg, q)
    est = fit_latent_map(arrays, bias=action_bias, sigma=SIGMA)
    for _ in range(2 if estimate_offsets else 0):
        _profile(trials, cfg, q, est, SIGMA, offsets=True, steps=False)
        arrays = _arrays(trials, cfg, q)
        est = fit_latent_map(arrays, bias=action_bias, sigma=SIGMA, start=est)
    ratio = None
    # the fit: the sequences within a few spreads, the step ratio profiled there; with the
    # sway, which depends on the count, estimated again at the new count and the offsets
    # profiled again on the corrected samples
    rounds = (2 if sway else 1) if estimate_steps else (1 if sway or sigma != SIGMA else 0)
    for k in range(rounds):
        if sway:
            for tr in trials:
                estimate_sway(tr, cfg, q, est)
        _set_radius(trials, sigma if sigma is not None else est["sigma"] if k else SWAY_SIGMA)
        arrays = _arrays(trials, cfg, q)
        est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
        _set_radius(trials, est["sigma"])
        if estimate_steps:
            ratio = _profile(
                trials, cfg, q, est, est["sigma"], offsets=estimate_offsets and sway, steps=True
            )
            arrays = _arrays(trials, cfg, q)
            est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
    if not rounds:
        _set_radius(trials, SIGMA)
        arrays = _arrays(trials, cfg, q)
        est = fit_latent_map(arrays, bias=action_bias, sigma=SIGMA, start=est)
    modules = tuple(cfg.module_names)
    out: dict[str, Any] = {
        "subject": trials[0].subject,
        "n_steps": arrays.n_steps,
        "n_intervals": arrays.n_intervals,
        "step_ratio": ratio,
        "trials": [
            {
                "trial": tr.trial,
                "n_steps": tr.n_steps,
                "offset_deg": float(np.rad2deg(tr.offset)),
                "sway_m": None if tr.sway is None else tr.sway[0],
                "sway_hz": None if tr.sway is None else tr.sway[1],
            }
            for tr in trials
        ],
    }
    if method == "mle":
        b = est["action_bias"]
        out |= {
            "weights": {"mean": est["w"].tolist()},
            "eta": {"mean": est["eta"]},
            "action_bias": None if b is None else {"mean": b.tolist()},
            "sigma": {"mean": est["sigma"]},
            "log_likelihood": est["log_likelihood"],
            "diagnostics": None,
        }
    else:
        import arviz_base

        from bayes_modirl.inference.diagnostics import (
            sampler_diagnostics,
            sampler_problems,
            warn_sampler_problems,
        )
        from bayes_modirl.inference.latent import sample_latent
        from bayes_modirl.inference.model import ACTION_BIAS_SCALE
        from bayes_modirl.inference.summary import _posterior_moments

        mcmc = sample_latent(
            arrays,
            np.full(len(modules), alpha),
            draws=draws,
            warmup=warmup,
            chains=chains,
            seed=seed,
            bias_scale=ACTION_BIAS_SCALE if action_bias else None,
            sigma=sigma,
            progress=progress,
        )
        samples = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
        stats = {"diverging": np.asarray(mcmc.get_extra_fields(group_by_chain=True)["diverging"])}
        dt = arviz_base.from_dict(
            {"posterior": samples, "sample_stats": stats},
            dims={"w": ["module"], "action_bias": ["action"]},
            coords={"module": list(modules)},
        )

        def scalar(name: str) -> dict[str, float | None]:
            return {k: v[0] for k, v in _posterior_moments(dt, name, CI_PROB).items()}

        diagnostics = sampler_diagnostics(dt, ["w", "eta"])
        warn_sampler_problems(
            [f"subject {out['subject']}: {p}" for p in sampler_problems(diagnostics, eta_free=True)]
        )
        out |= {
            "weights": _posterior_moments(dt, "w", CI_PROB),
            "eta": scalar("eta"),
            "action_bias": _posterior_moments(dt, "action_bias", CI_PROB) if action_bias else None,
            "sigma": scalar("sigma") if sigma is None else {"mean": sigma},
            "diagnostics": diagnostics,
        }
    out["seconds"] = time.perf_counter() - start
    return out


def summary_table(result: dict[str, Any]) -> pd.DataFrame:
    """One row per subject and module: the weight's mean (sd and 94 % HDI for NUTS), η."""
    rows = []
    for f in result["fits"]:
        w = f["weights"]
        for n, module in enumerate(result["modules"]):
            row = {"subject": f["subject"], "module": module, "mean": w["mean"][n]}
            for k in ("sd", "hdi_low", "hdi_high"):
                if k in w:
                    row[k] = w[k][n]
            row["eta"] = f["eta"]["mean"]
            if f["diagnostics"]:
                row["r_hat_max"] = f["diagnostics"]["r_hat_max"]
            rows.append(row)
    return pd.DataFrame(rows)
