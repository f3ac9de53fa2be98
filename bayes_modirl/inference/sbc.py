r"""Simulation-based calibration (Talts et al. 2018): rank statistics and their uniformity tests.

Draw parameters :math:`\tilde\theta` from the prior, simulate data from them, and draw
:math:`L` posterior samples :math:`\theta_1, \dots, \theta_L` given those data. If the
posterior computation is exact and the samples are independent, the rank

.. math::

    r = \#\{l : \theta_l < \tilde\theta\}

of every scalar parameter is uniform on :math:`\{0, \dots, L\}`; repeated over many
simulations, any departure from uniformity reveals a bias (a sloped ECDF), a posterior that
is too narrow (a U-shaped histogram) or too wide (a hump).

This module holds the statistics only (NumPy and SciPy, no sampler):

- :func:`thin` keeps ``L`` draws of a chain, spaced by its effective sample size, so that
  they are nearly independent (autocorrelated draws make the ranks over-dispersed);
- :func:`rank_statistic` computes ranks, breaking ties at random so that parameters with a
  discrete posterior (Gridwalk's grid) still have exactly uniform ranks;
- three tests of uniformity: :func:`chi_square_test` on binned ranks, :func:`ks_test` on
  randomised PIT values ``(r + U) / (L + 1)`` (exactly uniform under the null), and
  :func:`ecdf_test`, the graphical test of Säilynoja, Bürkner and Vehtari (2022) whose
  simultaneous band :func:`ecdf_band` is drawn in the ECDF-difference plots.

The ECDF of the ranks is evaluated at :math:`z_i = i / (L + 1)`, :math:`i = 1, \dots, L`,
where :math:`K_i = \#\{r < i\}` is exactly Binomial(:math:`M`, :math:`z_i`) for :math:`M`
uniform ranks; the joint law of all :math:`K_i` is simulated from multinomial counts, so the
band and the test are exact up to Monte Carlo error in their level, for any ``L``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.stats

__all__ = [
    "EcdfBand",
    "chi_square_test",
    "ecdf_band",
    "ecdf_statistic",
    "ecdf_test",
    "histogram_band",
    "ks_test",
    "rank_statistic",
    "simulate_ecdf_statistic",
    "thin",
    "uniformity_tests",
]

N_ECDF_SIMULATIONS: int = 10_000
"""Default number of simulated uniform rank samples behind the ECDF band and test."""


def _check_ranks(ranks: np.ndarray, n_kept: int) -> np.ndarray:
    ranks = np.asarray(ranks)
    if ranks.ndim != 1 or ranks.size == 0:
        raise ValueError(f"ranks must be a non-empty 1-d array, got shape {ranks.shape}")
    if not np.issubdtype(ranks.dtype, np.integer):
        if not np.array_equal(ranks, np.rint(ranks)):
            raise ValueError("ranks must be integers")
        ranks = ranks.astype(np.int64)
    if n_kept < 1:
        raise ValueError(f"n_kept must be at least 1, got {n_kept}")
    if ranks.min() < 0 or ranks.max() > n_kept:
        raise ValueError(f"ranks must lie in 0..{n_kept}, got {ranks.min()}..{ranks.max()}")
    return ranks


def thin(draws: np.ndarray, n_kept: int, ess: float | None = None) -> tuple[np.ndarray, int]:
    """Keep ``n_kept`` draws, spaced by the chains' autocorrelation.

    The stride is ``ceil(C * D / ess)`` (one kept draw per effective draw), at least 1 and at
    most what the chains allow; each chain gives the same number of draws, counted back from
    its end.

    Parameters
    ----------
    draws : numpy.ndarray, shape (C, D, ...)
        Posterior draws of C chains with D draws each.
    n_kept : int
        Number of draws to keep, a multiple of C with ``n_kept <= C * D``.
    ess : float, optional
        Effective sample size of the draws (all chains together); ``None`` keeps every
        ``D // (n_kept / C)``-th draw (the widest spacing).

    Returns
    -------
    kept : numpy.ndarray, shape (n_kept, ...)
    stride : int
        Spacing of the kept draws within a chain.
    """
    draws = np.asarray(draws)
    if draws.ndim < 2:
        raise ValueError(f"draws must have shape (C, D, ...), got {draws.shape}")
    n_chains, n_draws = draws.shape[:2]
    if n_kept < 1 or n_kept % n_chains:
        raise ValueError(f"n_kept must be a positive multiple of {n_chains} chains, got {n_kept}")
    per_chain = n_kept // n_chains
    if per_chain > n_draws:
        raise ValueError(f"cannot keep {n_kept} of {n_chains} x {n_draws} draws")
    widest = n_draws // per_chain
    stride = widest
    if ess is not None and np.isfinite(ess) and ess > 0:
        stride = min(widest, max(1, math.ceil(n_chains * n_draws / ess)))
    kept = draws[:, ::-1][:, ::stride][:, :per_chain]
    return kept.reshape(n_kept, *draws.shape[2:]), int(stride)


def rank_statistic(
    draws: np.ndarray,
    truth: np.ndarray,
    rng: np.random.Generator,
    *,
    atol: float = 0.0,
) -> np.ndarray:
    """Rank of each true value among posterior draws, ties broken uniformly at random.

    Parameters
    ----------
    draws : numpy.ndarray, shape (L, P)
        Posterior draws of P scalar parameters.
    truth : numpy.ndarray, shape (P,)
        The values the data were simulated from.
    rng : numpy.random.Generator
        Source of the tie-breaking.
    atol : float, default 0
        Draws within ``atol`` of the truth count as ties (for values on a grid that went
        through floating-point arithmetic).

    Returns
    -------
    numpy.ndarray of int64, shape (P,)
        ``#{draws < truth} + U`` with ``U`` uniform on ``0..#{draws tied with truth}``, so the
        rank is uniform on ``0..L`` under a calibrated posterior, discrete or continuous.
    """
    draws = np.asarray(draws, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if draws.ndim != 2 or truth.shape != draws.shape[1:]:
        raise ValueError(f"draws (L, P) and truth (P,) do not match: {draws.shape}, {truth.shape}")
    less = np.sum(draws < truth - atol, axis=0)
    ties = np.sum(np.abs(draws - truth) <= atol, axis=0)
    return (less + rng.integers(0, ties + 1)).astype(np.int64)


def chi_square_test(ranks: np.ndarray, n_kept: int, bins: int) -> tuple[float, float]:
    """Pearson's chi-square test of uniform ranks in ``bins`` equal bins.

    Parameters
    ----------
    ranks : numpy.ndarray of int, shape (M,)
        Ranks in ``0..n_kept``.
    n_kept : int
        Number of posterior draws behind each rank (L).
    bins : int
        Number of bins; must divide ``n_kept + 1`` so every bin holds as many rank values.

    Returns
    -------
    statistic, p_value : float
    """
    ranks = _check_ranks(ranks, n_kept)
    if bins < 2 or (n_kept + 1) % bins:
        raise ValueError(f"bins must be >= 2 and divide n_kept + 1 = {n_kept + 1}, got {bins}")
    counts = np.bincount(ranks * bins // (n_kept + 1), minlength=bins)
    result = scipy.stats.chisquare(counts)
    return float(result.statistic), float(result.pvalue)


def ks_test(ranks: np.ndarray, n_kept: int, rng: np.random.Generator) -> tuple[float, float]:
    """Kolmogorov--Smirnov test of the randomised PIT values ``(r + U) / (L + 1)``.

    With ``U ~ Uniform(0, 1)`` added to each discrete rank, the values are exactly
    Uniform(0, 1) under the null, so the continuous KS test applies.

    Returns
    -------
    statistic, p_value : float
    """
    ranks = _check_ranks(ranks, n_kept)
    pit = (ranks + rng.random(ranks.size)) / (n_kept + 1)
    result = scipy.stats.kstest(pit, "uniform")
    return float(result.statistic), float(result.pvalue)


def _tail_probabilities(counts_below: np.ndarray, n_ranks: int, z: np.ndarray) -> np.ndarray:
    """Two-sided binomial tail probability ``2 min(P(K <= k), P(K >= k))``, capped at 1."""
    lower = scipy.stats.binom.cdf(counts_below, n_ranks, z)
    upper = scipy.stats.binom.sf(counts_below - 1, n_ranks, z)
    return np.minimum(1.0, 2.0 * np.minimum(lower, upper))


def _eval_points(n_kept: int) -> np.ndarray:
    return np.arange(1, n_kept + 1) / (n_kept + 1)


def ecdf_statistic(ranks: np.ndarray, n_kept: int) -> float:
    """Smallest two-sided binomial tail probability of the rank ECDF over ``z_i = i/(L+1)``.

    Small values mean that the ECDF strays far from the uniform CDF somewhere.

    Parameters
    ----------
    ranks : numpy.ndarray of int, shape (M,)
    n_kept : int
        L.

    Returns
    -------
    float
    """
    ranks = _check_ranks(ranks, n_kept)
    below = np.cumsum(np.bincount(ranks, minlength=n_kept + 1))[:-1]  # K_i = #{r < i}
    return float(_tail_probabilities(below, ranks.size, _eval_points(n_kept)).min())


def simulate_ecdf_statistic(
    n_ranks: int, n_kept: int, n_simulations: int, rng: np.random.Generator
) -> np.ndarray:
    """The null distribution of :func:`ecdf_statistic`, by simulation.

    Parameters
    ----------
    n_ranks : int
        M, the number of ranks (simulations) in a sample.
    n_kept : int
        L.
    n_simulations : int
        Number of simulated samples of M uniform ranks.
    rng : numpy.random.Generator

    Returns
    -------
    numpy.ndarray, shape (n_simulations,)
    """
    counts = rng.multinomial(n_ranks, np.full(n_kept + 1, 1.0 / (n_kept + 1)), size=n_simulations)
    below = np.cumsum(counts, axis=1)[:, :-1]
    return _tail_probabilities(below, n_ranks, _eval_points(n_kept)).min(axis=1)


def ecdf_test(
    ranks: np.ndarray,
    n_kept: int,
    rng: np.random.Generator,
    n_simulations: int = N_ECDF_SIMULATIONS,
) -> float:
    """P-value of the graphical ECDF test (Säilynoja et al. 2022).

    The probability, under uniform ranks, of an ECDF at least as far from uniform (by
    :func:`ecdf_statistic`) as the observed one; ``(1 + #{S_sim <= S_obs}) / (1 + n_sim)``.
    The ECDF leaves the ``1 - a`` band of :func:`ecdf_band` exactly when this p-value is
    below about ``a``.
    """
    observed = ecdf_statistic(ranks, n_kept)
    null = simulate_ecdf_statistic(len(ranks), n_kept, n_simulations, rng)
    return float((1 + np.sum(null <= observed)) / (1 + n_simulations))


class EcdfBand(NamedTuple):
    """Simultaneous confidence band of the ECDF of M uniform ranks in ``0..L``.

    Attributes
    ----------
    z : numpy.ndarray, shape (L,)
        Evaluation points ``i / (L + 1)``.
    lower, upper : numpy.ndarray, shape (L,)
        Band of the ECDF values ``#{r < i} / M``: all L values lie inside it together with
        probability ``prob`` when the ranks are uniform.
    prob : float
        Simultaneous coverage.
    pointwise : float
        The two-sided pointwise tail probability that defines the band.
    """

    z: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    prob: float
    pointwise: float


def ecdf_band(
    n_ranks: int,
    n_kept: int,
    prob: float,
    rng: np.random.Generator,
    n_simulations: int = N_ECDF_SIMULATIONS,
) -> EcdfBand:
    """Simultaneous band for the ECDF of uniform ranks (Säilynoja et al. 2022, simulation).

    The pointwise level ``g`` is the ``1 - prob`` quantile of the simulated
    :func:`ecdf_statistic`; at each ``z_i`` the band holds the counts ``k`` whose two-sided
    binomial tail probability is at least ``g``.

    Parameters
    ----------
    n_ranks : int
        M.
    n_kept : int
        L.
    prob : float
        Simultaneous coverage, e.g. 0.95 or 0.99.
    rng : numpy.random.Generator
    n_simulations : int, default 10,000

    Returns
    -------
    EcdfBand
    """
    if not 0 < prob < 1:
        raise ValueError(f"prob must lie in (0, 1), got {prob}")
    null = simulate_ecdf_statistic(n_ranks, n_kept, n_simulations, rng)
    level = float(np.quantile(null, 1.0 - prob, method="inverted_cdf"))
    z = _eval_points(n_kept)
    k = np.arange(n_ranks + 1)[:, None]
    inside = _tail_probabilities(k, n_ranks, z[None, :]) >= level  # (M + 1, L)
    lower = np.argmax(inside, axis=0)
    upper = n_ranks - np.argmax(inside[::-1], axis=0)
    return EcdfBand(z, lower / n_ranks, upper / n_ranks, prob, level)


def histogram_band(n_ranks: int, bins: int, prob: float) -> tuple[float, float]:
    """Pointwise ``prob`` interval of one bin's count of M uniform ranks in ``bins`` bins.

    Returns
    -------
    low, high : float
        Binomial(M, 1/bins) quantiles ``(1 - prob)/2`` and ``(1 + prob)/2``.
    """
    dist = scipy.stats.binom(n_ranks, 1.0 / bins)
    return float(dist.ppf((1 - prob) / 2)), float(dist.ppf((1 + prob) / 2))


def uniformity_tests(
    ranks: np.ndarray,
    n_kept: int,
    bins: int,
    rng: np.random.Generator,
    n_simulations: int = N_ECDF_SIMULATIONS,
) -> dict[str, float]:
    """P-values of the three uniformity tests of one parameter's ranks.

    Returns
    -------
    dict
        ``{"chi_square": p, "ks": p, "ecdf": p}``.
    """
    return {
        "chi_square": chi_square_test(ranks, n_kept, bins)[1],
        "ks": ks_test(ranks, n_kept, rng)[1],
        "ecdf": ecdf_test(ranks, n_kept, rng, n_simulations),
    }
