"""The model's steps from a dense tracker recording: step times, smoothed positions, actions.

A head tracker samples the body path many times per model step, with the lateral sway of
the gait, a few millimetres of noise and timing jitter (:mod:`bayes_modirl.world.tracker`
simulates one). Resampling such a recording by arc length and taking the nearest action per
step (:func:`~bayes_modirl.world.trajectory.encode_trajectory`) measures the heading with the
sway in it (±6° at 2.5 cm and 0.9 Hz) and the noise of two samples, and its steps drift
against the walker's. Measured on simulated walkers, the heading errors are what biases η
(states in the wrong heading bin), more than the actions. :func:`track_steps` therefore

1. places the model's steps at equal intervals of time, as many as the path has step lengths
   (:func:`step_times`); when the recording shows straight segments between turns, the
   count that fits them best (the walker's own steps);
2. fits the positions at those times by a penalised least-squares linear spline
   (:func:`fit_positions`: knots every ``smooth`` seconds, one model step by default), which
   averages the samples of each step;
3. splits the direction of every step into the model's discrete turns, a slow drift (the
   part of the heading the action set does not reach) and the gait sway, a sinusoid of slowly
   varying amplitude at the stride frequency found in the data (:func:`decompose_headings`),
   alternating between decoding the turns and fitting the sway;
4. removes the sway from the positions (:func:`remove_sway`).

The states are then observed along the corrected positions with the decoded heading, so
that the heading changes between steps are the decoded actions (plus the drift).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.ndimage import median_filter, uniform_filter1d
from scipy.signal import lombscargle
from scipy.sparse.linalg import spsolve

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import wrap_angle
from bayes_modirl.world.trajectory import nearest_action

__all__ = [
    "MIN_SAMPLES_PER_STEP",
    "TrackedSteps",
    "decompose_headings",
    "fit_positions",
    "is_dense",
    "path_steps",
    "remove_sway",
    "samples_per_step",
    "step_times",
    "track_steps",
    "usable_times",
]

#: Fewest samples per model step (median) for which the steps are fitted from the samples;
#: sparser recordings are resampled by arc length.
MIN_SAMPLES_PER_STEP = 2.0
#: Stride frequencies searched for the gait sway (Hz).
SWAY_BAND_HZ = (0.5, 2.5)
#: Knot spacing of the heading drift (s): the time scale on which the heading may leave the
#: lattice of the decoded turns.
DRIFT_SECONDS = 2.0
#: Knot spacing of the sway's amplitude and phase, in sway periods.
SWAY_ENVELOPE_PERIODS = 4.0
#: Alternations of turn decoding and sway fitting.
SWAY_ITERATIONS = 4
#: The step count is taken from the fit of straight segments only when its residual is at
#: most this share of the median residual over the candidate counts (a clear dip).
STEP_DIP = 0.8
#: Most step counts scored by :func:`step_times`.
MAX_CANDIDATES = 41


@dataclass(frozen=True)
class TrackedSteps:
    """The model's steps fitted to a recording.

    Attributes
    ----------
    t
        Step times (s), shape (M,): ``points[i]`` is where the walker is at ``t[i]``.
    points
        Positions, sway removed, shape (M, 2).
    heading
        Walking direction of each step ``points[i] → points[i + 1]`` (rad), shape (M − 1,).
    actions
        Decoded action of each heading change ``i → i + 1``, shape (M − 2,).
    turns
        Those heading changes as measured, the sway taken out (rad), shape (M − 2,).
    sway
        Amplitude of the fitted lateral sway (m, root mean square), 0 when none was fitted.
    sway_hz
        Its frequency (Hz), ``nan`` when none was fitted.
    """

    t: np.ndarray
    points: np.ndarray
    heading: np.ndarray
    actions: np.ndarray
    turns: np.ndarray
    sway: float
    sway_hz: float


def samples_per_step(t: np.ndarray, xy: np.ndarray, step_length: float) -> float:
    """Median number of samples per model step of a recording.

    Parameters
    ----------
    t
        Sample times (s), shape (K,), increasing.
    xy
        Positions (m), shape (K, 2).
    step_length
        The model's step length (m).
    """
    duration = float(t[-1] - t[0])
    if len(t) < 3 or not duration > 0:
        return 0.0
    step = step_length / _speed(t, xy)
    return float(step / np.median(np.diff(t)))


def usable_times(t: np.ndarray | None) -> bool:
    """Whether sample times can place the steps: present, finite, strictly increasing."""
    return t is not None and bool(np.isfinite(t).all()) and bool(np.all(np.diff(t) > 0))


def is_dense(t: np.ndarray | None, xy: np.ndarray, step_length: float) -> bool:
    """Whether a recording's steps are fitted to its samples (:func:`track_steps`) by default.

    It needs :func:`usable_times` and at least :data:`MIN_SAMPLES_PER_STEP` samples per
    model step.
    """
    return usable_times(t) and samples_per_step(t, xy, step_length) >= MIN_SAMPLES_PER_STEP


def path_steps(t: np.ndarray, xy: np.ndarray, step_length: float) -> float:
    """The smoothed path's length in model steps (cubic spline, knots every 0.5 s)."""
    return float(t[-1] - t[0]) * _speed(t, xy) / step_length


def _speed(t: np.ndarray, xy: np.ndarray) -> float:
    """Mean walking speed (m/s) from a cubic least-squares spline with knots every 0.5 s."""
    knots = _knots(t[0], t[-1], 0.5, 3)
    spline = _spline(t, xy, knots, 3)
    grid = np.linspace(t[0], t[-1], max(10 * len(knots), 2000))
    length = float(np.hypot(*np.diff(spline(grid), axis=0).T).sum())
    return max(length, 1e-9) / float(t[-1] - t[0])


def _knots(t0: float, t1: float, spacing: float, k: int) -> np.ndarray:
    """Clamped knot vector over [t0, t1] with interior knots about ``spacing`` apart."""
    n = max(round((t1 - t0) / spacing), 1)
    return np.concatenate([[t0] * k, np.linspace(t0, t1, n + 1), [t1] * k])


def _design(x: np.ndarray, knots: np.ndarray, k: int) -> sp.csr_array:
    """Sparse B-spline design matrix, shape (len(x), len(knots) − k − 1)."""
    return sp.csr_array(BSpline.design_matrix(np.clip(x, knots[0], knots[-1]), knots, k))


def _solve(X: sp.csr_array, y: np.ndarray, penalty: float = 1e-6) -> np.ndarray:
    """Least squares with a small second-difference penalty (gaps are bridged by lines)."""
    n = X.shape[1]
    D = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(max(n - 2, 0), n))
    scale = float(np.mean(X.multiply(X).sum(axis=0))) or 1.0
    A = (X.T @ X + penalty * scale * (D.T @ D) + 1e-12 * scale * sp.eye(n)).tocsc()
    return np.asarray(spsolve(A, X.T @ y)).reshape(n, *y.shape[1:])


def _spline(t: np.ndarray, y: np.ndarray, knots: np.ndarray, k: int) -> BSpline:
    return BSpline(knots, _solve(_design(t, knots, k), y), k)


def step_times(t: np.ndarray, xy: np.ndarray, step_length: float) -> np.ndarray:
    """Times of the model's steps: equal intervals from the first sample to the last.

    Their number is the path's length over the step length. Candidates from 5 % below to 8 %
    above that estimate (the smoothed length cuts the corners of a turning walker) are
    scored by the residual of a linear spline with knots at the step times; when one scores
    clearly best (:data:`STEP_DIP`), the recording shows the walker's straight steps and
    that count is taken.

    Parameters
    ----------
    t, xy, step_length
        As for :func:`samples_per_step`.

    Returns
    -------
    numpy.ndarray
        Step times, shape (M,), from ``t[0]`` to ``t[-1]``.
    """
    n0 = path_steps(t, xy, step_length)
    lo, hi = max(int(np.floor(0.95 * n0)), 1), max(int(np.ceil(1.08 * n0)), 2)
    candidates = np.unique(
        np.linspace(lo, hi, min(hi - lo + 1, MAX_CANDIDATES)).round().astype(int)
    )
    rss = np.array([_linear_rss(t, xy, n) for n in candidates])
    best = int(np.argmin(rss))
    n = int(candidates[best]) if rss[best] <= STEP_DIP * np.median(rss) else max(round(n0), 1)
    return np.linspace(t[0], t[-1], n + 1)


def _linear_rss(t: np.ndarray, xy: np.ndarray, n: int) -> float:
    knots = np.concatenate([[t[0]], np.linspace(t[0], t[-1], n + 1), [t[-1]]])
    X = _design(t, knots, 1)
    return float(np.sum((X @ _solve(X, xy) - xy) ** 2))


def fit_positions(
    t: np.ndarray, xy: np.ndarray, at: np.ndarray, smooth: float | None = None
) -> np.ndarray:
    """Positions at the times ``at`` from a penalised least-squares linear spline.

    Parameters
    ----------
    t
        Sample times (s), shape (K,), increasing.
    xy
        Positions (m), shape (K, 2).
    at
        Times to evaluate (s), shape (M,), increasing, within ``[t[0], t[-1]]``.
    smooth
        Knot spacing (s); ``None``: knots at ``at`` (one per model step).

    Returns
    -------
    numpy.ndarray
        Shape (M, 2).
    """
    if smooth is None:
        knots = np.concatenate([[at[0]], at, [at[-1]]])
    else:
        knots = _knots(t[0], t[-1], smooth, 1)
    coef = _solve(_design(t, knots, 1), xy)
    return np.asarray(_design(at, knots, 1) @ coef)


def decompose_headings(
    direction: np.ndarray, cfg: WorldConfig, step_seconds: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Split measured step directions into discrete turns, a slow drift and the gait sway.

    ``direction[i] = h₀ + Σ_{j ≤ i} turn(a_j) + drift(i) + sway(i) + rest(i)``, with the
    actions decoded by the nearest turn of the sway-free heading changes, ``drift`` a cubic
    spline with knots every :data:`DRIFT_SECONDS` and ``sway`` a sinusoid at the frequency
    of the largest periodogram peak of the residual in :data:`SWAY_BAND_HZ`, its amplitude
    and phase cubic splines with knots every :data:`SWAY_ENVELOPE_PERIODS` periods. Decoding
    and fitting alternate :data:`SWAY_ITERATIONS` times. What is left (noise, and the turns
    of a walker whose heading changes by less than half an action per step) is smoothed over
    three steps (a running median, then a running mean), soft-thresholded at twice the
    noise that smoothing leaves (so that noise alone adds nothing) and kept in the heading.

    Parameters
    ----------
    direction
        Measured direction of each step (rad), shape (S,), S ≥ 2.
    cfg
        World configuration (the action set).
    step_seconds
        Duration of one step (s).

    Returns
    -------
    actions : numpy.ndarray
        Shape (S − 1,): the action of each heading change.
    heading : numpy.ndarray
        Shape (S,): the sway-free heading, ``h₀ + Σ turns + drift + rest``.
    sway : numpy.ndarray
        Shape (S,): the sway's part of each measured direction (rad).
    sway_hz : float
        Frequency of the sway (Hz).
    """
    d = np.unwrap(np.asarray(direction, float))
    n = len(d)
    i = np.arange(n, dtype=float)
    turns = np.asarray(cfg.turns_rad)
    Bd = _design(i, _knots(0.0, n - 1.0, DRIFT_SECONDS / step_seconds, 3), 3)
    lo, hi = (f * step_seconds for f in SWAY_BAND_HZ)  # cycles per step
    freqs = np.linspace(lo, min(hi, 0.45), 300)
    sway = np.zeros(n)
    drift = np.zeros(n)
    f0 = float("nan")
    for _ in range(SWAY_ITERATIONS):
        c = d - sway
        actions = nearest_action(wrap_angle(np.diff(c)), cfg)
        lattice = c[0] + np.concatenate([[0.0], np.cumsum(turns[actions])])
        r = d - lattice
        if n < 8:  # too short for a sway: only the drift
            drift = np.asarray(Bd @ _solve(Bd, r))
            break
        residual = r - Bd @ _solve(Bd, r)
        power = lombscargle(i, residual - residual.mean(), 2 * np.pi * freqs)
        f0 = float(freqs[np.argmax(power)])
        Be = _design(i, _knots(0.0, n - 1.0, SWAY_ENVELOPE_PERIODS / f0, 3), 3)
        cos = sp.diags(np.cos(2 * np.pi * f0 * i))
        sin = sp.diags(np.sin(2 * np.pi * f0 * i))
        X = sp.hstack([Bd, cos @ Be, sin @ Be]).tocsr()
        coef = _solve(X, r, penalty=0.0)
        k = Bd.shape[1]
        drift = np.asarray(Bd @ coef[:k])
        sway = np.asarray(X[:, k:] @ coef[k:])
    # what neither the lattice nor the slow drift holds (a person's gentle turns between
    # two actions), with the noise of single steps taken out by a short robust smoother
    rest = d - sway - lattice - drift
    noise = 1.4826 * float(np.median(np.abs(rest - np.median(rest))))  # robust sd
    rest = uniform_filter1d(median_filter(rest, size=3, mode="nearest"), size=3, mode="nearest")
    # soft threshold at twice the noise left after smoothing: noise alone is set to zero
    rest = np.sign(rest) * np.maximum(np.abs(rest) - 2 * noise / np.sqrt(3), 0.0)
    return actions, lattice + drift + rest, sway, f0 / step_seconds


def remove_sway(
    points: np.ndarray, heading: np.ndarray, sway: np.ndarray, step_seconds: float
) -> tuple[np.ndarray, float]:
    """Positions without the lateral sway that turned the step directions by ``sway``.

    The lateral offset at each point is the running sum of ``step length × sway`` with its
    slow trend removed (a sway has none); it is taken off along the normal of the heading.

    Parameters
    ----------
    points
        Step positions, shape (M, 2).
    heading
        Sway-free heading of each step, shape (M − 1,).
    sway
        The sway's part of each step's direction (rad), shape (M − 1,).
    step_seconds
        Duration of one step (s).

    Returns
    -------
    points : numpy.ndarray
        Shape (M, 2).
    rms : float
        Root mean square of the removed offset (m).
    """
    length = np.hypot(*np.diff(points, axis=0).T)
    offset = np.concatenate([[0.0], np.cumsum(length * np.sin(sway))])
    i = np.arange(len(offset), dtype=float)
    B = _design(i, _knots(0.0, len(offset) - 1.0, DRIFT_SECONDS / step_seconds, 3), 3)
    offset = offset - B @ _solve(B, offset)
    h = np.concatenate([heading[:1], heading])  # the direction arriving at each point
    normal = np.stack([-np.sin(h), np.cos(h)], axis=1)
    return points - offset[:, None] * normal, float(np.sqrt(np.mean(offset**2)))


def track_steps(
    t: np.ndarray, xy: np.ndarray, cfg: WorldConfig, *, smooth: float | None = None
) -> TrackedSteps:
    """Fit the model's steps to a dense recording (see the module's description).

    Parameters
    ----------
    t
        Sample times (s), shape (K,), strictly increasing.
    xy
        Positions (m), shape (K, 2).
    cfg
        World configuration (step length, action set).
    smooth
        Knot spacing of the position spline (s); ``None``: one model step.

    Returns
    -------
    TrackedSteps
    """
    t = np.asarray(t, float)
    xy = np.asarray(xy, float)
    at = step_times(t, xy, cfg.step_length)
    step_seconds = float(at[1] - at[0])
    points = fit_positions(t, xy, at, smooth)
    seg = np.diff(points, axis=0)
    direction = np.arctan2(seg[:, 1], seg[:, 0])
    if len(direction) < 2:
        none = np.zeros(0)
        return TrackedSteps(at, points, direction, none.astype(int), none, 0.0, float("nan"))
    actions, heading, sway, sway_hz = decompose_headings(direction, cfg, step_seconds)
    turns = wrap_angle(np.diff(np.unwrap(direction) - sway))
    points, rms = remove_sway(points, heading, sway, step_seconds)
    return TrackedSteps(at, points, wrap_angle(heading), actions, turns, rms, sway_hz)
