"""Fitting sparse recordings without encoding them: the decisions between samples summed out.

:func:`fit_sparse` takes raw trajectories and layouts (tables or CSV paths) of recordings
that sample less often than the walker steps (a few Hz), and fits the module weights, η and
optionally the action bias with a likelihood that sums over the actions between two samples
instead of inventing them (``docs/real_recordings.md``, "Sparse recordings").

By default (``position="hidden"``) the walker's body position and the head's gait sway are
hidden states and each sample a noisy measurement of them
(:mod:`bayes_modirl.inference.tracking`): one gait frequency per walker is found by
likelihood (:func:`gait_frequency`), the body path is filtered, the candidate sequences are
walked between its filtered positions, and the tracker noise is inferred. With
``position="sample"`` every interval starts at its recorded sample instead
(:mod:`bayes_modirl.inference.latent`); its emission's spread ``sigma`` holds the sway
(:data:`SIGMA`, 3.5 cm), or ``sway=True`` estimates each trial's sway as a sinusoid
(:func:`estimate_sway`) and takes it off the samples.

Per trial, the model's steps are equal in time from the first sample to the last, as many
as a ratio times the smoothed path's length in steps
(:func:`~bayes_modirl.world.kinematics.path_steps`): one ratio per walker, the most likely
of :data:`STEP_RATIOS` (``profile_steps``, the default), or with the body hidden, each
trial's duration times one walking speed per walker, the most likely of
:data:`SPEED_RATIOS` times its smoothed paths' speed; or 1; or counts given (``n_steps``).
The heading lattice's offset is estimated by maximum likelihood (a profile over
:data:`N_OFFSETS` offsets at a pilot estimate, twice); with the body hidden, the final fit
sums each trial's likely offsets (:data:`MIX_NATS`, :data:`MIX_MAX`) with a uniform prior
instead of fixing one, and observes every sequence's decision states at
:data:`~bayes_modirl.world.sparse.BODY_POINTS` positions about its start, with the filter's
uncertainty of the body there, the policy averaged over them (a few millimetres move the
binned distances near the walkway and the objects).

The posterior is summarised from draws of the Laplace approximation at the
maximum-likelihood estimate (``method="laplace"``, the default), or sampled by NUTS.
"""

from __future__ import annotations

import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from bayes_modirl.errors import FitError, InputError
from bayes_modirl.inference.candidates import Candidates
from bayes_modirl.workflow.encode import layouts_from_table
from bayes_modirl.workflow.io import read_layout, read_trajectories
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.kinematics import path_steps
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.sparse import candidate_sequences, lattice_unit

if TYPE_CHECKING:
    from bayes_modirl.inference.latent import LatentArrays
    from bayes_modirl.inference.tracking import TrackingArrays

__all__ = [
    "BOUNDARY_W",
    "MIN_SAMPLES",
    "MIX_MAX",
    "MIX_NATS",
    "N_OFFSETS",
    "REACH_NOISE_M",
    "REACH_SD",
    "SIGMA",
    "SPEED_RATIOS",
    "STEP_RATIOS",
    "TRIAL_DEFICIT_NATS",
    "UNREACHED_SHARE",
    "SparseTrial",
    "estimate_sway",
    "fit_sparse",
    "gait_frequency",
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

#: With the body hidden: an interval is *unreached* when no sequence of the world's
#: actions predicts its next sample within this many sd of the filter's predictive
#: spread (a squared Mahalanobis distance beyond 25: the walker's own sequence lies that
#: far with probability 4e-6); a trial with more than :data:`UNREACHED_SHARE` of its
#: intervals unreached is one the world's actions cannot explain, and its walker is not
#: fitted (:class:`~bayes_modirl.errors.FitError`, naming the trial and what would help).
REACH_SD = 5.0
UNREACHED_SHARE = 0.05
#: The tracker noise (m) at most assumed when judging reach: a head tracker's noise and
#: gait sway together (:data:`SIGMA`). A noise estimated larger than this absorbs misses
#: that the world's actions leave, and is itself reported.
REACH_NOISE_M = SIGMA
#: ... or whose log likelihood per interval lies this far below the walker's median
#: trial's (nats; trials of one walker differ by a fraction of a nat per interval).
TRIAL_DEFICIT_NATS = 3.0

CI_PROB = 0.94

#: A maximum-likelihood weight below this lies at the simplex's boundary: the Laplace
#: approximation is then taken at the posterior mode (:func:`_laplace`).
BOUNDARY_W = 1e-3

#: Fewest samples (with a position) per trial: two intervals.
MIN_SAMPLES = 3


class SparseTrial:
    """One trial's samples and layout, with its step count and lattice offset."""

    def __init__(
        self, subject: str, trial: str, t: np.ndarray, xy: np.ndarray, layout: Any, cfg: WorldConfig
    ) -> None:
        self.subject, self.trial, self.t, self.xy, self.layout = subject, trial, t, xy, layout
        self.path_steps = path_steps(t, xy, cfg.step_length)
        self.n_steps = max(round(self.path_steps), 2)
        self.offset = 0.0
        self.offset_ll: dict[float, float] = {}
        self.mixture: list[float] = []
        self.mixture_probability: list[float] = []
        self.filtered_sd: np.ndarray | None = None
        self.body_sd: np.ndarray | None = None
        self.radius = 0.0
        self.keep = 24
        self.raw_xy = xy
        self.sway: tuple[float, float] | None = None
        self.skipped = np.zeros(len(t) - 1, bool)
        self.unreached: float | None = None

    def set_speed(self, speed: float, cfg: WorldConfig) -> None:
        """Take the trial's duration times ``speed`` (m/s) over the step length as its
        step count."""
        duration = float(self.t[-1] - self.t[0])
        self.n_steps = max(round(speed * duration / cfg.step_length), 2)

    def set_step_ratio(self, ratio: float) -> None:
        """Take ``ratio`` × the smoothed path's length in steps as the step count."""
        self.n_steps = max(round(ratio * self.path_steps), 2)

    def candidates(self, cfg: WorldConfig, offset: float | None = None) -> Candidates:
        """The trial's candidate sequences at its step count, lattice offset (or
        ``offset``) and radius (their states averaged over ``body_sd``, when set); keeps
        their ``skipped`` intervals (which depend on the count alone)."""
        c = candidate_sequences(
            self.t, self.xy, self.layout, cfg, self.n_steps,
            self.offset if offset is None else offset, keep=self.keep, radius=self.radius,
            body_sd=self.body_sd,
        )  # fmt: skip
        self.skipped = c.skipped
        return c


def sparse_trials(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    cfg: WorldConfig,
) -> list[SparseTrial]:
    """The trials of a recording, validated, in file order.

    Raises
    ------
    InputError
        A trial without usable sample times (the first row whose time is missing or not
        after the previous sample's is named), with fewer than :data:`MIN_SAMPLES` samples,
        or without a layout; a layout with no object of a kind the world's modules look at.
    """
    where = str(trajectories) if not isinstance(trajectories, pd.DataFrame) else "trajectories"
    traj = (
        trajectories if isinstance(trajectories, pd.DataFrame) else read_trajectories(trajectories)
    )
    lay_where = str(layout) if not isinstance(layout, pd.DataFrame) else "layout"
    lay = layout if isinstance(layout, pd.DataFrame) else read_layout(layout, cfg.object_kinds)
    for module in cfg.modules:
        kind = getattr(module, "objects", None)
        if kind and not (lay["kind"] == kind).any():
            raise InputError(
                f"{lay_where}: no object of kind {kind!r}, which module {module.name!r} looks "
                f"at (expected rows with kind = {kind} in some trial)"
            )
    layouts = layouts_from_table(lay, lay_where, cfg)
    per_subject = "subject" in lay.columns
    trials = []
    for (subject, trial), g in traj.groupby(["subject", "trial"], sort=False):
        g = g.dropna(subset=["x", "y"])
        name = f"{where}: subject {subject}, trial {trial}"
        if "t" not in g.columns:
            raise InputError(f"{where}: sparse fitting needs a 't' column of sample times")
        t = g["t"].to_numpy(float)
        _check_times(t, g.index.to_numpy(), name)
        if len(g) < MIN_SAMPLES:
            raise InputError(
                f"{name}: {len(g)} samples with a position; a sparse fit needs at least "
                f"{MIN_SAMPLES} per trial"
            )
        key = (str(subject), str(trial)) if per_subject else (str(trial),)
        match = [k for k in layouts if tuple(map(str, k)) == key]
        if not match:
            raise InputError(f"{lay_where}: no layout for subject {subject}, trial {trial}")
        trials.append(
            SparseTrial(
                str(subject), str(trial), t, g[["x", "y"]].to_numpy(float), layouts[match[0]], cfg
            )
        )
    if not trials:
        raise InputError(f"{where}: no trials")
    return trials


def _check_times(t: np.ndarray, rows: np.ndarray, name: str) -> None:
    """Raise naming the first sample (its line in the file: the row index + 2) whose time is
    missing or not after the previous one's."""
    bad = ~np.isfinite(t)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name}, line {rows[i] + 2}: no time 't' for a sample with a position")
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):
        i = int(back[0]) + 1
        raise InputError(
            f"{name}, line {rows[i] + 2}: time {t[i]:g} s is not after the previous sample's "
            f"({t[i - 1]:g} s); sparse fitting needs increasing times in file order"
        )


def _arrays(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    gait_hz: float | None = None,
    *,
    mixture: bool = False,
) -> LatentArrays | TrackingArrays:
    """The likelihood's arrays: the samples as start points, or (with ``gait_hz``) the
    body and the gait hidden, the candidates walked between the trials' current ``xy``;
    with ``mixture``, one candidate set per offset of each trial's ``mixture``."""
    from bayes_modirl.inference.latent import latent_arrays
    from bayes_modirl.inference.tracking import tracking_arrays

    if gait_hz is None:
        return latent_arrays([tr.candidates(cfg) for tr in trials], q.features)
    sets = _sets(trials, mixture=mixture)
    return tracking_arrays(
        [tr.candidates(cfg, off) for _, tr, off in sets],
        q.features,
        gait_hz,
        shift=[tr.raw_xy - tr.xy for _, tr, _ in sets],
        groups=[k for k, _, _ in sets],
    )


def _sets(trials: list[SparseTrial], *, mixture: bool) -> list[tuple[int, SparseTrial, float]]:
    """The candidate sets of :func:`_arrays` in order: ``(trial index, trial, offset)``."""
    return [
        (k, tr, off)
        for k, tr in enumerate(trials)
        for off in (tr.mixture if mixture and tr.mixture else [tr.offset])
    ]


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
    gait_hz: float | None = None,
) -> float | None:
    """Set each trial's lattice offset (to the best of :data:`N_OFFSETS`) and then the
    walker's step ratio (the best of :data:`STEP_RATIOS`, for all trials together) by
    likelihood at ``est``; return that ratio (``None`` when not profiled)."""
    from bayes_modirl.inference.latent import log_likelihood_at

    bias = est.get("action_bias")

    def ll(group: list[SparseTrial]) -> float:
        arrays = _arrays(group, cfg, q, gait_hz)
        return log_likelihood_at(arrays, est["w"], est["eta"], bias, sigma)

    if offsets:
        unit, _ = lattice_unit(cfg)
        grid = [float(g) for g in np.arange(N_OFFSETS) * unit / N_OFFSETS]
        for tr in trials:
            tr.offset_ll = {}
            for g in grid:
                tr.offset = g
                tr.offset_ll[g] = ll([tr])
            tr.offset = max(tr.offset_ll, key=tr.offset_ll.get)
    if not steps:
        return None
    totals = []
    for r in STEP_RATIOS:
        for tr in trials:
            tr.set_step_ratio(r)
        totals.append(sum(ll([tr]) for tr in trials))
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

    from bayes_modirl.inference.latent import (
        device_arrays,
        latent_arrays,
        sway_on_grid,
        sway_value_and_grad,
    )
    from bayes_modirl.inference.optimise import lbfgs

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

    res = lbfgs(objective, x_best)
    a, b, f = res.x if np.isfinite(res.fun) and -res.fun >= best else x_best
    phase = 2 * np.pi * f * c.times
    trial.xy = trial.raw_xy - (a * np.sin(phase) + b * np.cos(phase))[:, None] * c.normal
    trial.sway = (float(np.hypot(a, b)), float(f))
    return trial.sway


def _walk_from_samples(trials: list[SparseTrial]) -> None:
    """Walk the trials' candidates between their recorded samples again (the first pass
    with the body hidden: within :data:`FIRST_RADIUS_M`, at least 24 per start heading)."""
    for tr in trials:
        tr.xy, tr.radius, tr.keep = tr.raw_xy, FIRST_RADIUS_M, 24


def gait_frequency(
    trials: list[SparseTrial], cfg: WorldConfig, q: QTables, est: dict[str, Any]
) -> tuple[float, TrackingArrays]:
    """The walker's gait frequency (Hz) by likelihood at ``est``, the body and gait hidden.

    A profile over a grid of :data:`GAIT_GRID_HZ` in :data:`SWAY_BAND_HZ` (below 0.45 × the
    sampling rate), the tracker noise at :data:`PILOT_NOISE_M`, refined between the best
    point's neighbours; one frequency for all the trials, walked from the recorded samples.

    Returns
    -------
    frequency : float
    arrays : TrackingArrays
        The trials' arrays at that frequency.
    """
    from dataclasses import replace

    from scipy.optimize import minimize_scalar

    from bayes_modirl.inference.latent import device_arrays, log_likelihood_at

    _walk_from_samples(trials)
    arrays = device_arrays(_arrays(trials, cfg, q, gait_hz=1.0))
    bias = est.get("action_bias")

    def ll(f: float) -> float:
        at = replace(arrays, frequency=np.float32(f))
        return log_likelihood_at(at, est["w"], est["eta"], bias, PILOT_NOISE_M)

    rate = min((len(tr.t) - 1) / float(tr.t[-1] - tr.t[0]) for tr in trials)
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
    return frequency, replace(arrays, frequency=np.float32(frequency))


def fit_sparse(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    *,
    method: str = "laplace",
    position: str = "hidden",
    world: WorldConfig | None = None,
    qtables: QTables | None = None,
    sigma: float | tuple[float, float] | str | None = None,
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
        ``"laplace"`` (draws from the Laplace approximation at the maximum-likelihood
        estimate: seconds; the default), ``"nuts"`` (the posterior by NUTS: tens of minutes
        per subject with ``position="hidden"``) or ``"mle"`` (the estimate alone).
    position
        ``"hidden"`` (default): the walker's body position and the head's gait sway are
        hidden states, the samples noisy measurements of them
        (:mod:`bayes_modirl.inference.tracking`), with one gait frequency per walker found
        by likelihood (:func:`gait_frequency`). ``"sample"``: every interval starts at its
        recorded sample (:mod:`bayes_modirl.inference.latent`), the sway absorbed by
        ``sigma`` or estimated as a sinusoid (``sway``).
    world, qtables
        World configuration and its unit Q-tables (default: the package's world).
    sigma
        ``None`` (default): the tracker noise inferred (LogNormal prior around 2 cm) with
        ``position="hidden"``; the spread of a recorded position about the walker's fixed
        at :data:`SIGMA` (3.5 cm: a head tracker's gait sway and noise) with
        ``position="sample"``. A number fixes it (m); ``(along, across)`` the path gives
        its two spreads (``"sample"`` only); ``"infer"`` infers an isotropic one.
    sway
        With ``position="sample"``: estimate each trial's gait sway by maximum likelihood
        (:func:`estimate_sway`) and take it off the samples first (again at the profiled
        step count); then give a smaller ``sigma`` or ``"infer"``.
    action_bias
        Whether to fit intrinsic action preferences (zero-sum normal, scale 1 nat).
    alpha
        Dirichlet concentration of the weights' prior.
    draws, warmup, chains, seed, progress
        NUTS settings (``"laplace"``: ``draws × chains`` draws, with ``seed``).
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
        ``eta``, ``action_bias`` (or ``None``), ``sigma``, ``log_likelihood`` (at the
        estimate), ``diagnostics`` (NUTS; else ``None``), ``step_ratio`` (the model steps
        over the smoothed paths' length in steps, when profiled; else ``None``),
        ``speed_m_s`` (the model steps' length over the recording's time), ``position``,
        ``gait_hz`` (``"hidden"``; else ``None``), ``trials``
        (``trial``, ``n_steps``, the lattice's ``offset_deg`` (the most probable), with
        the body hidden and the offsets estimated ``offsets_deg`` and
        ``offset_probability`` (the offsets summed over in the final fit and their
        posterior probabilities at the estimate; else ``None``), the sinusoidal sway
        found with ``sway``, and with the body hidden ``unreached``, the share of its
        intervals that no sequence of the world's actions reaches, :data:`REACH_SD`),
        ``warnings`` (what the fit noticed: a few unreached intervals, the Laplace
        approximation moved to the posterior mode, the sampler's problems; each also
        issued as a Python warning), ``seconds``. A subject that could not be fitted has
        ``subject``, ``error`` (why, and what would help) and ``seconds`` alone, and the
        others are fitted.

    Raises
    ------
    FitError
        When no subject could be fitted (each one's reason in the message).
    """
    from bayes_modirl.inference.estimators import check_estimator

    check_estimator(method, sparse=True, action_bias=action_bias)
    if position not in ("hidden", "sample"):
        raise InputError(f"position must be 'hidden' or 'sample', got {position!r}")
    hidden = position == "hidden"
    if isinstance(sigma, str) and sigma != "infer":
        raise InputError(f"sigma must be a number, two numbers, 'infer' or None, got {sigma!r}")
    if hidden and (sway or np.ndim(sigma) != 0):
        raise InputError(
            "position='hidden' models the gait sway itself and takes one isotropic sigma "
            "(the tracker noise); sway=True and (along, across) need position='sample'"
        )
    if sigma == "infer":
        sigma = None
    elif sigma is None and not hidden:
        sigma = SIGMA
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
        "hidden": hidden,
    }
    import jax

    fits = []
    for s in subjects:
        start = time.perf_counter()
        try:
            fit = _fit_walker([tr for tr in trials if tr.subject == s], cfg, q, **settings)
        except FitError as e:
            fit = {"subject": s, "error": str(e), "seconds": time.perf_counter() - start}
            if progress:
                print(f"  subject {s}: not fitted: {e}", file=sys.stderr, flush=True)
        fits.append(fit)
        # each fit compiles dozens of programs; XLA's CPU compiler has run out of memory
        # mappings after a few fits in one process when they were kept
        jax.clear_caches()
    failed = [f for f in fits if "error" in f]
    if len(failed) == len(fits):
        raise FitError("no subject could be fitted: " + " | ".join(
            f"subject {f['subject']}: {f['error']}" for f in failed
        ))  # fmt: skip
    for f in fits:
        if "error" in f:
            warnings.warn(f"subject {f['subject']} not fitted: {f['error']}", stacklevel=2)
        for note in f.get("warnings", []):
            warnings.warn(f"subject {f['subject']}: {note}", stacklevel=2)
    return {
        "method": method,
        "position": position,
        "modules": list(cfg.module_names),
        "sigma": sigma,
        "fits": fits,
    }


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
    hidden: bool,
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
    ratio = gait_hz = None
    notes: list[str] = []
    if hidden:
        arrays, est, ratio, gait_hz = _fit_hidden(
            trials, cfg, q, est, sigma, action_bias, estimate_offsets, estimate_steps, progress
        )
        notes += _check_reach(trials, cfg, arrays, est, mixture=estimate_offsets)
    else:
        arrays, est, ratio = _fit_sampled(
            trials, cfg, q, est, sigma, action_bias, estimate_offsets, estimate_steps, sway
        )
    modules = tuple(cfg.module_names)
    out: dict[str, Any] = {
        "subject": trials[0].subject,
        "n_steps": sum(tr.n_steps for tr in trials),
        "n_intervals": sum(len(tr.t) - 1 for tr in trials),
        "step_ratio": ratio,
        "speed_m_s": sum(tr.n_steps for tr in trials)
        * cfg.step_length
        / sum(float(tr.t[-1] - tr.t[0]) for tr in trials),
        "position": "hidden" if hidden else "sample",
        "gait_hz": gait_hz,
        "trials": [
            {
                "trial": tr.trial,
                "n_steps": tr.n_steps,
                "offset_deg": float(np.rad2deg(tr.offset)),
                "offsets_deg": [float(np.rad2deg(o)) for o in tr.mixture] or None,
                "offset_probability": tr.mixture_probability or None,
                "sway_m": None if tr.sway is None else tr.sway[0],
                "sway_hz": None if tr.sway is None else tr.sway[1],
                "unreached": tr.unreached,
            }
            for tr in trials
        ],
        "warnings": notes,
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
        out |= _posterior(
            arrays, est, modules, method=method, sigma=sigma, action_bias=action_bias,
            alpha=alpha, draws=draws, warmup=warmup, chains=chains, seed=seed,
            progress=progress, notes=notes,
        )  # fmt: skip
        out["log_likelihood"] = est["log_likelihood"]
    out["seconds"] = time.perf_counter() - start
    return out


def _fit_sampled(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    est: dict[str, Any],
    sigma: float | tuple[float, float] | None,
    action_bias: bool,
    estimate_offsets: bool,
    estimate_steps: bool,
    sway: bool,
) -> tuple[LatentArrays, dict[str, Any], float | None]:
    """The fit with every interval started at its recorded sample (``position="sample"``):
    the sequences within a few spreads, the step ratio profiled there; with the sway, which
    depends on the count, estimated again at the new count and the offsets profiled again on
    the corrected samples."""
    from bayes_modirl.inference.latent import fit_latent_map

    ratio = None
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
    return arrays, est, ratio


def _profile_speed(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    est: dict[str, Any],
    gait_hz: float,
    speeds: list[float],
) -> float:
    """Set every trial's step count from the most likely of ``speeds`` (m/s), one for all
    the trials, at ``est`` (the sequences walked between their current samples); return it."""
    from bayes_modirl.inference.latent import log_likelihood_at

    bias = est.get("action_bias")
    values = []
    for v in speeds:
        for tr in trials:
            tr.set_speed(v, cfg)
        arrays = _arrays(trials, cfg, q, gait_hz)
        values.append(log_likelihood_at(arrays, est["w"], est["eta"], bias, PILOT_NOISE_M))
    best = float(speeds[int(np.argmax(values))])
    for tr in trials:
        tr.set_speed(best, cfg)
    return best


def _walk_along_body(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    arrays: TrackingArrays,
    est: dict[str, Any],
    gait_hz: float,
) -> TrackingArrays:
    """Filter the body at ``est`` (``arrays`` walked between the trials' current ``xy``),
    take its positions as the trials' ``xy`` (within :data:`BODY_RADIUS_M`, at least
    :data:`BODY_KEEP` per start heading) and its sd as their ``filtered_sd``, and return
    the arrays walked between them."""
    from bayes_modirl.inference.tracking import filtered_body

    body, sd = filtered_body(arrays, [tr.xy for tr in trials], est, est["sigma"])
    for tr, xy, s in zip(trials, body, sd, strict=True):
        tr.xy, tr.radius, tr.keep, tr.filtered_sd = xy, BODY_RADIUS_M, BODY_KEEP, s
    return _arrays(trials, cfg, q, gait_hz)


def _refit_speed(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    est: dict[str, Any],
    gait_hz: float,
    speed: float,
    *,
    sigma: float | None,
    action_bias: bool,
) -> tuple[float, TrackingArrays, dict[str, Any]]:
    """The most likely of the speeds that give each trial up to :data:`SPEED_STEPS` steps
    more or fewer than ``speed``, each with the body filtered again from the recorded
    samples and the estimate refitted there (a profile at fixed parameters is not sharp
    enough: a step too few per trial moved the weights by 0.1). Leaves the trials' counts
    and body at the best; returns the speed, its arrays and estimate."""
    from bayes_modirl.inference.latent import fit_latent_map

    steps = np.mean([tr.n_steps for tr in trials])
    best: tuple | None = None
    for k in range(-SPEED_STEPS, SPEED_STEPS + 1):
        v = speed * (1 + k / steps)
        for tr in trials:
            tr.set_speed(v, cfg)
        _walk_from_samples(trials)
        arrays = _walk_along_body(trials, cfg, q, _arrays(trials, cfg, q, gait_hz), est, gait_hz)
        fitted = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
        if best is None or fitted["log_likelihood"] > best[2]["log_likelihood"]:
            best = (v, arrays, fitted, [tr.xy for tr in trials])
    v, arrays, fitted, body = best
    for tr, xy in zip(trials, body, strict=True):
        tr.set_speed(v, cfg)
        tr.xy = xy
    return v, arrays, fitted


def _fit_hidden(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    est: dict[str, Any],
    sigma: float | None,
    action_bias: bool,
    estimate_offsets: bool,
    estimate_steps: bool,
    progress: bool,
) -> tuple[TrackingArrays, dict[str, Any], float | None, float]:
    """The fit with the body and the gait hidden (``position="hidden"``): the gait
    frequency and the walking speed (and with it the step counts) on the sequences walked
    between the recorded samples, the gait again at those counts; then twice, the body
    filtered, the sequences walked between its filtered positions and the estimate; after
    the first time, the lattice's offsets profiled again and the speed chosen again by
    refitted estimates."""
    from bayes_modirl.inference.latent import fit_latent_map

    est = {**est, "sigma": PILOT_NOISE_M if sigma is None else sigma}
    # the gait and the walking speed, on the sequences walked between the recorded samples
    gait_hz, arrays = gait_frequency(trials, cfg, q, est)
    speed = None
    if estimate_steps:
        smooth = sum(tr.path_steps for tr in trials) * cfg.step_length
        smooth /= sum(float(tr.t[-1] - tr.t[0]) for tr in trials)
        speed = _profile_speed(trials, cfg, q, est, gait_hz, [smooth * r for r in SPEED_RATIOS])
        gait_hz, arrays = gait_frequency(trials, cfg, q, est)
    if progress:
        print(f"  gait {gait_hz:.3f} Hz; the body filtered", file=sys.stderr, flush=True)
    # twice: the body filtered, the sequences walked between its positions, the estimate;
    # after the first, the speed again among its neighbours, each refitted
    for k in range(2):
        arrays = _walk_along_body(trials, cfg, q, arrays, est, gait_hz)
        est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
        if estimate_offsets and k == 0:
            _profile(trials, cfg, q, est, est["sigma"], offsets=True, steps=False, gait_hz=gait_hz)
            arrays = _arrays(trials, cfg, q, gait_hz)
            est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
        if speed is not None and k == 0:
            speed, arrays, est = _refit_speed(
                trials, cfg, q, est, gait_hz, speed, sigma=sigma, action_bias=action_bias
            )
    # the final fit: the decisions' states averaged over the body's uncertainty, and the
    # lattice's offsets summed over
    for tr in trials:
        tr.body_sd = tr.filtered_sd
    if estimate_offsets:
        arrays, est = _fit_offset_mixture(trials, cfg, q, est, gait_hz, sigma, action_bias)
    else:
        arrays = _arrays(trials, cfg, q, gait_hz)
        est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
    ratio = None if speed is None else speed / smooth
    return arrays, est, ratio, gait_hz


@dataclass(frozen=True)
class _Reach:
    """How well one trial's best-explained candidate set reaches its samples."""

    unreached: np.ndarray  # (J,) bool: beyond REACH_SD of every sequence
    timed: int  # intervals not skipped for their timing
    median_sd: float  # the nearest sequence's median distance, in predictive sd
    per_interval: float  # log likelihood per timed interval (nats)

    @property
    def share(self) -> float:
        return float(self.unreached.sum() / max(self.timed, 1))


def _check_reach(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    arrays: TrackingArrays,
    est: dict[str, Any],
    *,
    mixture: bool,
) -> list[str]:
    """Find the trials that the world's actions do not explain, at the estimate.

    Per trial (its best-explained candidate set): the share of its intervals that no
    sequence reaches (:data:`REACH_SD`, with the tracker noise at most
    :data:`REACH_NOISE_M`), set as its ``unreached``, and its log likelihood per interval.
    A trial with more than :data:`UNREACHED_SHARE` unreached, or whose log likelihood per
    interval lies more than :data:`TRIAL_DEFICIT_NATS` below the walker's median trial (a
    shared tracker noise grown to absorb it), raises :class:`FitError` naming it and what
    would explain it, and so does a tracker noise estimated above :data:`REACH_NOISE_M`
    (naming the trials that miss most); a trial with a few unreached intervals is a
    warning, returned."""
    from bayes_modirl.inference.tracking import interval_terms

    noise = float(est["sigma"])
    ell, misses = interval_terms(arrays, est, noise)
    if noise > REACH_NOISE_M:  # the misses at a tracker's noise: one more filter pass
        _, misses = interval_terms(arrays, est, REACH_NOISE_M)
    found: dict[int, _Reach] = {}
    base = 0
    for k, tr, _ in _sets(trials, mixture=mixture):
        n = len(tr.t) - 1
        m, v = misses[base : base + n], ell[base : base + n]
        base += n
        timed = ~tr.skipped
        total = int(timed.sum())
        reach = _Reach(
            unreached=timed & ~(m <= REACH_SD**2),
            timed=total,
            median_sd=float(np.sqrt(np.median(np.minimum(m[timed], 1e12)))) if total else 0.0,
            per_interval=float(v[timed].sum() / max(total, 1)),
        )
        if k not in found or reach.per_interval > found[k].per_interval:
            found[k] = reach
    typical = float(np.median([r.per_interval for r in found.values()]))
    notes, bad = [], []
    for k, tr in enumerate(trials):
        r = found[k]
        tr.unreached = r.share
        deficit = typical - r.per_interval if len(trials) > 1 else 0.0
        if r.share > UNREACHED_SHARE or deficit > TRIAL_DEFICIT_NATS:
            bad.append((tr, r))
        elif r.unreached.any():
            notes.append(
                f"trial {tr.trial}: {r.unreached.sum()} of {r.timed} intervals end more than "
                f"{REACH_SD:g} sd from every sequence of the world's actions"
            )
    if noise > REACH_NOISE_M:
        # the noise absorbed the misses: name the trials that miss most at a tracker's noise
        ranked = sorted(found, key=lambda k: -found[k].share)
        bad = bad or [(trials[k], found[k]) for k in ranked if found[k].unreached.any()]
        bad = bad or [(trials[k], found[k]) for k in ranked]
        prefix = (
            f"the tracker noise comes out at {100 * noise:.2g} cm, more than a head tracker's "
            f"noise and gait sway together ({100 * REACH_NOISE_M:g} cm): the samples are "
            "explained as noise, not by the world's actions; at that noise "
        )
        raise FitError(prefix + _unexplained(bad, trials, cfg, typical))
    if bad:
        raise FitError(_unexplained(bad, trials, cfg, typical))
    return notes


def _chords(tr: SparseTrial) -> np.ndarray:
    """The distance (m) between the trial's consecutive recorded samples, shape (J,)."""
    return np.hypot(*np.diff(tr.raw_xy, axis=0).T)


def _unexplained(
    bad: list[tuple[SparseTrial, _Reach]],
    trials: list[SparseTrial],
    cfg: WorldConfig,
    typical: float,
) -> str:
    """The message of a walker whose trials the world's actions cannot explain: which
    trials, how far off, and what would explain them (the walker's speed changing where
    the samples move much less or much more than the model's steps; else larger turns)."""
    from bayes_modirl.workflow.check import step_turns, suggest_turns

    parts, ratios = [], []
    for tr, r in bad:
        part = (
            f"trial {tr.trial}: {r.unreached.sum()} of {r.timed} intervals "
            f"({r.share:.0%}) end more than {REACH_SD:g} predictive sd from every sequence "
            f"of the world's actions (median {r.median_sd:.3g} sd), "
            f"{r.per_interval:.3g} nats per interval"
        )
        if len(trials) > 1 and typical - r.per_interval > TRIAL_DEFICIT_NATS:
            part += f" ({typical - r.per_interval:.3g} below the walker's median trial)"
        parts.append(part)
        ratios.append(_chords(tr)[r.unreached])
    typical_chord = np.median(np.concatenate([_chords(t) for t in trials]))
    moved = np.median(np.concatenate(ratios)) / typical_chord if ratios else 1.0
    largest = float(np.max(np.abs(cfg.turns_deg)))
    if not 0.5 <= moved <= 1.5:
        help_ = (
            f"in those intervals the samples move {moved:.2g} × as far as in the walker's "
            "typical interval: the walker stops or changes speed there, which the model's "
            "steps (equal in time, one speed per walker) cannot follow; split the trial "
            "where the speed changes"
        )
    else:
        spacing = float(np.median(_chords(bad[0][0])))
        turns = np.concatenate([step_turns(tr.raw_xy, spacing) for tr, _ in bad])
        q95 = float(np.quantile(np.abs(turns), 0.95)) if turns.size else 0.0
        help_ = (
            f"the heading changes between samples reach ±{q95:.3g}° (95 %) against the "
            f"largest turn of {largest:g}°"
        )
        suggestion = suggest_turns(turns, cfg, factor=1.0)
        if suggestion is not None and max(suggestion[0]) > largest:
            listed = ", ".join(f"{t:g}" for t in suggestion[0])
            help_ += (
                f": larger turns would explain them, e.g. a world file with turns_deg = "
                f"[{listed}] (bayes-modirl world --out world.toml, edit, then --world "
                "world.toml)"
            )
        else:
            steps = ", ".join(f"{tr.n_steps} for trial {tr.trial}" for tr, _ in bad)
            speed = sum(t.n_steps for t in trials) * cfg.step_length
            speed /= sum(float(t.t[-1] - t.t[0]) for t in trials)
            help_ += (
                f": the turns reach them, the step count may not (the walker's speed came "
                f"out at {speed:.2g} m/s: {steps} model steps; short recordings fix it "
                "poorly): give the counts when known (n_steps=) or record longer trials"
            )
    return "; ".join(parts) + f". {help_[0].upper()}{help_[1:]}; or leave these trials out."


def _fit_offset_mixture(
    trials: list[SparseTrial],
    cfg: WorldConfig,
    q: QTables,
    est: dict[str, Any],
    gait_hz: float,
    sigma: float | None,
    action_bias: bool,
) -> tuple[TrackingArrays, dict[str, Any]]:
    """The lattice's offsets profiled at ``est`` along the current body, each trial's
    likely ones (:data:`MIX_NATS`, :data:`MIX_MAX`) summed over, and the estimate refitted
    on that mixture; sets each trial's ``mixture`` and ``mixture_probability`` (the
    offsets' posterior probabilities at the estimate) and returns the arrays and estimate."""
    from bayes_modirl.inference.latent import fit_latent_map
    from bayes_modirl.inference.tracking import set_log_likelihoods

    _profile(trials, cfg, q, est, est["sigma"], offsets=True, steps=False, gait_hz=gait_hz)
    for tr in trials:
        best = tr.offset_ll[tr.offset]
        near = [o for o, v in tr.offset_ll.items() if v >= best - MIX_NATS]
        tr.mixture = sorted(near, key=lambda o: -tr.offset_ll[o])[:MIX_MAX]
    arrays = _arrays(trials, cfg, q, gait_hz, mixture=True)
    est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
    ell = iter(set_log_likelihoods(arrays, est, est["sigma"]))
    for tr in trials:
        v = np.array([next(ell) for _ in tr.mixture])
        p = np.exp(v - v.max())
        tr.mixture_probability = (p / p.sum()).tolist()
        tr.offset = tr.mixture[int(np.argmax(p))]
    return arrays, est


def _posterior(
    arrays: LatentArrays | TrackingArrays,
    est: dict[str, Any],
    modules: tuple[str, ...],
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
    notes: list[str],
) -> dict[str, Any]:
    """The posterior summary: NUTS, or draws from the Laplace approximation at ``est``.

    Where the Laplace approximation at ``est`` does not exist or would mislead (see
    :func:`_laplace`), it is taken at the posterior mode in the unconstrained coordinates
    instead, said in ``notes``; the sampler's problems are added to ``notes`` too."""
    import arviz_base

    from bayes_modirl.inference.diagnostics import sampler_diagnostics, sampler_problems
    from bayes_modirl.inference.latent import sample_latent
    from bayes_modirl.inference.model import ACTION_BIAS_SCALE
    from bayes_modirl.inference.summary import _posterior_moments

    if method == "laplace":
        found = _laplace(arrays, est, action_bias, sigma, alpha, draws * chains, seed, notes)
        groups = {"posterior": {k: v[None] for k, v in found.items()}}
    else:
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
        extra = mcmc.get_extra_fields(group_by_chain=True)
        groups = {
            "posterior": samples,
            "sample_stats": {"diverging": np.asarray(extra["diverging"])},
        }
    dt = arviz_base.from_dict(
        groups,
        dims={"w": ["module"], "action_bias": ["action"]},
        coords={"module": list(modules)},
    )

    def scalar(name: str) -> dict[str, float | None]:
        return {k: v[0] for k, v in _posterior_moments(dt, name, CI_PROB).items()}

    diagnostics = None
    if method == "nuts":
        diagnostics = sampler_diagnostics(dt, ["w", "eta"])
        notes += sampler_problems(diagnostics, eta_free=True)
    return {
        "weights": _posterior_moments(dt, "w", CI_PROB),
        "eta": scalar("eta"),
        "action_bias": _posterior_moments(dt, "action_bias", CI_PROB) if action_bias else None,
        "sigma": scalar("sigma") if sigma is None else {"mean": sigma},
        "diagnostics": diagnostics,
    }


def _laplace(
    arrays: LatentArrays | TrackingArrays,
    est: dict[str, Any],
    action_bias: bool,
    sigma: float | tuple[float, float] | None,
    alpha: float,
    draws: int,
    seed: int,
    notes: list[str],
) -> dict[str, np.ndarray]:
    """Laplace draws at the maximum-likelihood estimate, or, where its Hessian is not
    positive definite or a weight lies at the simplex's boundary (below
    :data:`BOUNDARY_W`, where a normal in the weights' log-ratios spreads over the whole
    simplex), at the posterior mode in unconstrained coordinates (said in ``notes``);
    :class:`FitError` when neither exists."""
    from bayes_modirl.inference.latent import fit_latent_map, laplace_draws

    kw = {"bias": action_bias, "sigma": sigma}
    if np.min(est["w"]) < BOUNDARY_W:
        first = f"a weight at the simplex's boundary (below {BOUNDARY_W:g})"
    else:
        try:
            return laplace_draws(arrays, est, draws=draws, seed=seed, **kw)
        except FitError as e:
            first = str(e)
    prior = np.full(len(est["w"]), alpha)
    mode = fit_latent_map(arrays, start=est, alpha=prior, **kw)
    try:
        found = laplace_draws(arrays, mode, draws=draws, seed=seed, **kw)
    except FitError as second:
        raise FitError(f"{first}; {second}: try method='nuts'") from None
    w = ", ".join(f"{v:.3g}" for v in est["w"])
    notes.append(
        f"no Laplace approximation at the maximum-likelihood estimate (weights {w}): "
        f"{first}; it is taken at the posterior mode in unconstrained coordinates instead "
        "(priors included)"
    )
    return found


def summary_table(result: dict[str, Any]) -> pd.DataFrame:
    """One row per subject and module: the weight's mean (sd and 94 % HDI for NUTS), η."""
    rows = []
    for f in result["fits"]:
        if "error" in f:
            continue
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
