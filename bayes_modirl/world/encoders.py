"""State encoders of the three modules: the paper's log-compressed discretisation (§5).

Object modules (target, obstacle) see the nearest object of their kind:

* distance bin 0 is *contact* (``d < contact_radius``, 0.2 m);
* other distances fall in bin ``⌈|S_d| (1 − e^{−0.5·d·log 2})⌉`` ∈ {1, …, ``|S_d|``}
  (``|S_d|`` = 10);
* the relative bearing falls in one of 11 linear bins over −50°…50°; bearings beyond are
  clipped into the edge bins.

The walkway module sees the signed distance ρ to the centre line, binned by
``⌈|S_d| (0.5 + 0.5 (1 − 2^{−0.5|ρ|}) sign ρ)⌉`` ∈ {1, …, 11} (``|S_d|`` = 11; stored 0-based), and
the walkway direction relative to the walker's heading, binned like a bearing.

A module's state index is ``distance_bin * n_heading_bins + heading_bin`` (0 … 120).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from bayes_modirl.world.geometry import wrap_angle

if TYPE_CHECKING:
    from bayes_modirl.world.config import WorldConfig


def object_distance_bin(d: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """Distance bin of an object module: 0 = contact, else 1 … ``n_distance_bins``.

    Parameters
    ----------
    d
        Distances to the object's centre in metres, any shape.
    cfg
        World configuration.

    Returns
    -------
    numpy.ndarray
        Integer bins, same shape as ``d``.
    """
    d = np.asarray(d, dtype=float)
    n = cfg.n_distance_bins
    b = np.ceil(n * (1.0 - np.exp(-0.5 * d * np.log(2.0)))).astype(np.int64)
    b = np.clip(b, 1, n)
    return np.where(d < cfg.contact_radius, 0, b)


def walkway_distance_bin(rho: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """0-based signed-distance bin of the walkway module, 0 … ``n_walkway_bins − 1``.

    Parameters
    ----------
    rho
        Signed distance to the centre line (positive = left), any shape.
    cfg
        World configuration.

    Returns
    -------
    numpy.ndarray
        Integer bins, same shape; ``ρ = 0`` falls in the centre bin.
    """
    rho = np.asarray(rho, dtype=float)
    n = cfg.n_walkway_bins
    v = n * (0.5 + 0.5 * (1.0 - 2.0 ** (-0.5 * np.abs(rho))) * np.sign(rho))
    return np.clip(np.ceil(v).astype(np.int64), 1, n) - 1


def heading_bin(theta: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """Linear heading bin over ±``heading_limit_deg``; angles beyond go to the edge bins.

    Parameters
    ----------
    theta
        Angles in radians (any range; wrapped first), any shape.
    cfg
        World configuration.

    Returns
    -------
    numpy.ndarray
        Integer bins 0 … ``n_heading_bins − 1``, same shape.
    """
    deg = np.rad2deg(wrap_angle(theta))
    lim = cfg.heading_limit_deg
    width = 2 * lim / cfg.n_heading_bins
    b = np.floor((np.clip(deg, -lim, lim) + lim) / width).astype(np.int64)
    return np.clip(b, 0, cfg.n_heading_bins - 1)


def state_index(distance_bin: np.ndarray, heading_bin_: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """Combine a distance bin and a heading bin into a module state index (0 … S−1)."""
    return np.asarray(distance_bin) * cfg.n_heading_bins + np.asarray(heading_bin_)


def split_state(s: np.ndarray, cfg: WorldConfig) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`state_index`: ``(distance_bin, heading_bin)``."""
    s = np.asarray(s)
    return s // cfg.n_heading_bins, s % cfg.n_heading_bins


def encode_object(d: np.ndarray, bearing: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """State index of an object module from distance (m) and bearing (rad), same shape."""
    return state_index(object_distance_bin(d, cfg), heading_bin(bearing, cfg), cfg)


def encode_walkway(rho: np.ndarray, psi: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """State index of the walkway module from ρ (m) and walkway direction ψ (rad)."""
    return state_index(walkway_distance_bin(rho, cfg), heading_bin(psi, cfg), cfg)


# --- bin edges (inverse of the encoders), used to sample continuous states inside bins ----


def object_distance_edges(cfg: WorldConfig) -> np.ndarray:
    """Edges of the object distance bins, shape (n_distance_bins + 1, 2) as (low, high).

    Row 0 is contact ``[0, contact_radius)``; the last bin is capped at ``mc_max_distance``.
    """
    n = cfg.n_distance_bins
    k = np.arange(n + 1)
    with np.errstate(divide="ignore"):
        thresholds = -2.0 * np.log2(1.0 - k / n)  # d where n(1 − 2^{−d/2}) = k
    thresholds[-1] = max(cfg.mc_max_distance, thresholds[-2] + 1.0)
    lo = np.maximum(thresholds[:-1], cfg.contact_radius)
    hi = np.maximum(thresholds[1:], lo)
    return np.vstack([[0.0, cfg.contact_radius], np.stack([lo, hi], axis=1)])


def walkway_distance_edges(cfg: WorldConfig) -> np.ndarray:
    """Edges (low, high) of the walkway's signed-distance bins, shape (n_walkway_bins, 2).

    The outermost bins are capped at ±``mc_max_distance``.
    """
    n = cfg.n_walkway_bins
    v = np.arange(n + 1, dtype=float)
    with np.errstate(divide="ignore"):
        rho = np.where(
            v < n / 2,
            2.0 * np.log2(np.maximum(2.0 * v / n, 1e-300)),
            -2.0 * np.log2(np.maximum(2.0 - 2.0 * v / n, 1e-300)),
        )
    cap = max(cfg.mc_max_distance, np.abs(rho[1:-1]).max() + 1.0)
    rho[0], rho[-1] = -cap, cap
    return np.stack([rho[:-1], rho[1:]], axis=1)


def heading_edges(cfg: WorldConfig) -> np.ndarray:
    """Edges (low, high) of the heading bins in radians, shape (n_heading_bins, 2).

    The edge bins extend to ±π (they hold every bearing beyond the limit).
    """
    lim = cfg.heading_limit_deg
    e = np.deg2rad(np.linspace(-lim, lim, cfg.n_heading_bins + 1))
    e[0], e[-1] = -np.pi, np.pi
    return np.stack([e[:-1], e[1:]], axis=1)
