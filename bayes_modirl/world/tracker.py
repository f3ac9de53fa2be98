"""Recording a walk the way a head tracker does, for tests and benchmarks of the encoder.

A tracker on the head does not see the model's steps. It samples the body path at its own
rate (with timing jitter, and loses some samples), adds the lateral sway of the gait (the
head moves from side to side once per stride) and a little measurement noise, and gives no
body heading. :func:`record` turns the exact walks of the simulator into such recordings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tracker", "record"]


@dataclass(frozen=True)
class Tracker:
    """How a tracker records a walk.

    Attributes
    ----------
    rate_hz
        Nominal sampling rate (Hz).
    sway_m
        Amplitude of the lateral gait sway (m), perpendicular to the walking direction.
    sway_hz
        Frequency of the sway (Hz; about the stride frequency, 0.9 Hz).
    noise_m
        Standard deviation of the position noise on each coordinate (m).
    jitter
        Timing jitter: each sample's time moves by up to ± this fraction of the period.
    lost
        Probability that a sample is lost.
    """

    rate_hz: float = 90.0
    sway_m: float = 0.025
    sway_hz: float = 0.9
    noise_m: float = 0.003
    jitter: float = 0.2
    lost: float = 0.01


def record(
    xy: np.ndarray, step_seconds: float, tracker: Tracker, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Sample one walk as a tracker would.

    Parameters
    ----------
    xy
        The walker's exact positions at the start of every step and the end of the last,
        shape (T + 1, 2); it walks straight between them at a constant speed.
    step_seconds
        Duration of one model step (s).
    tracker
        The recording settings.
    rng
        Random generator.

    Returns
    -------
    t : numpy.ndarray
        Sample times (s), shape (K,), increasing.
    positions : numpy.ndarray
        Recorded positions, shape (K, 2).
    """
    xy = np.asarray(xy, float)
    duration = (len(xy) - 1) * step_seconds
    period = 1.0 / tracker.rate_hz
    nominal = np.arange(0.0, duration + 1e-9, period)
    t = nominal + rng.uniform(-tracker.jitter, tracker.jitter, nominal.shape) * period
    t = np.clip(t, 0.0, duration)
    t[0], t[-1] = 0.0, duration  # the walk's ends are seen
    keep = rng.uniform(size=t.shape) >= tracker.lost
    keep[[0, -1]] = True
    t = t[keep]
    u = t / step_seconds
    k = np.minimum(u.astype(int), len(xy) - 2)
    frac = (u - k)[:, None]
    body = xy[k] + frac * (xy[k + 1] - xy[k])
    seg = xy[k + 1] - xy[k]
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    phase = rng.uniform(0, 2 * np.pi)
    sway = tracker.sway_m * np.sin(2 * np.pi * tracker.sway_hz * t + phase)
    noise = rng.normal(0.0, tracker.noise_m, body.shape)
    return t, body + normal * sway[:, None] + noise
