"""SBC statistics: thinning, ranks with ties, uniformity tests (level and power), ECDF bands."""

import numpy as np
import pytest
import scipy.stats
from arviz_stats.ecdf_utils import get_pointwise_confidence_band, simulate_confidence_bands

from bayes_modirl.inference.sbc import (
    chi_square_test,
    ecdf_band,
    ecdf_statistic,
    ecdf_test,
    histogram_band,
    ks_test,
    rank_statistic,
    simulate_ecdf_statistic,
    thin,
    uniformity_tests,
)

L = 49  # draws per rank
M = 200  # ranks per sample


def _ranks_of_normal_posterior(rng, n, scale):
    """SBC ranks of a N(0, 1) prior with a posterior N(0, scale^2) that ignores the data.

    The posterior equals the prior (so the ranks are uniform) only when ``scale == 1``.
    """
    truth = rng.standard_normal(n)
    draws = scale * rng.standard_normal((n, L))
    return np.sum(draws < truth[:, None], axis=1)


def test_thin_spaces_draws_by_ess_and_keeps_the_end():
    draws = np.arange(2 * 100 * 1, dtype=float).reshape(2, 100, 1)
    kept, stride = thin(draws, 10, ess=40.0)  # 200 draws / 40 effective -> every 5th
    assert stride == 5 and kept.shape == (10, 1)
    np.testing.assert_array_equal(kept[:5, 0], [99, 94, 89, 84, 79])
    np.testing.assert_array_equal(kept[5:, 0], [199, 194, 189, 184, 179])
    assert thin(draws, 10, ess=1e6)[1] == 1
    assert thin(draws, 10, ess=1.0)[1] == 20  # capped: 5 draws per chain from 100
    assert thin(draws, 10, ess=None)[1] == 20
    with pytest.raises(ValueError, match="multiple of 2 chains"):
        thin(draws, 9)
    with pytest.raises(ValueError, match="cannot keep"):
        thin(draws, 202)


def test_ranks_break_ties_uniformly():
    """A discrete posterior equal to the prior still gives uniform ranks (randomised ties)."""
    rng = np.random.default_rng(1)
    grid = np.linspace(0, 1, 5)
    n = 4000
    truth = rng.choice(grid, size=n)
    ranks = np.array(
        [rank_statistic(rng.choice(grid, size=(L, 1)), truth[i : i + 1], rng)[0] for i in range(n)]
    )
    assert ranks.min() >= 0 and ranks.max() <= L
    assert chi_square_test(ranks, L, 10)[1] > 1e-3
    # without tie-breaking the same ranks are far from uniform
    plain = np.array([np.sum(rng.choice(grid, size=L) < t) for t in truth])
    assert chi_square_test(plain, L, 10)[1] < 1e-6


def test_rank_statistic_counts_draws_below_the_truth():
    rng = np.random.default_rng(0)
    draws = np.array([[0.1, 5.0], [0.2, 6.0], [0.3, 7.0]])
    np.testing.assert_array_equal(rank_statistic(draws, np.array([0.25, 0.0]), rng), [2, 0])
    ties = [rank_statistic(draws, np.array([0.2, 6.0]), rng) for _ in range(200)]
    assert {tuple(t) for t in ties} <= {(1, 1), (1, 2), (2, 1), (2, 2)}
    assert len({tuple(t) for t in ties}) == 4


def test_uniformity_tests_hold_their_level():
    """Under uniform ranks, each test rejects at 5 % about 5 % of the time."""
    rng = np.random.default_rng(2)
    n_rep = 400
    null = simulate_ecdf_statistic(M, L, 2000, rng)  # one null sample serves every repetition
    p = {"chi_square": [], "ks": [], "ecdf": []}
    for _ in range(n_rep):
        r = rng.integers(0, L + 1, size=M)
        p["chi_square"].append(chi_square_test(r, L, 10)[1])
        p["ks"].append(ks_test(r, L, rng)[1])
        p["ecdf"].append((1 + np.sum(null <= ecdf_statistic(r, L))) / (1 + null.size))
    # two-sided binomial acceptance region of the count, probability 0.999
    low, high = scipy.stats.binom(n_rep, 0.05).ppf([0.0005, 0.9995])
    for test, values in p.items():
        rejected = int(np.sum(np.array(values) < 0.05))
        assert low <= rejected <= high, (test, rejected)


@pytest.mark.parametrize(
    ("scale", "what"), [(0.5, "too narrow"), (2.0, "too wide")], ids=["narrow", "wide"]
)
def test_uniformity_tests_detect_miscalibration(scale, what):
    rng = np.random.default_rng(3)
    ranks = _ranks_of_normal_posterior(rng, M, scale)
    p = uniformity_tests(ranks, L, 10, rng)
    assert max(p.values()) < 1e-3, (what, p)
    calibrated = uniformity_tests(_ranks_of_normal_posterior(rng, M, 1.0), L, 10, rng)
    assert min(calibrated.values()) > 1e-3, calibrated


def test_a_biased_posterior_is_detected():
    rng = np.random.default_rng(4)
    truth = rng.standard_normal(M)
    draws = 0.6 + rng.standard_normal((M, L))  # shifted: ranks pile up low
    ranks = np.sum(draws < truth[:, None], axis=1)
    assert chi_square_test(ranks, L, 10)[1] < 1e-3
    assert ks_test(ranks, L, rng)[1] < 1e-3
    assert ecdf_test(ranks, L, rng) < 1e-3


def test_ecdf_band_matches_arviz_and_covers():
    """The band agrees with ArviZ's simulation method and covers uniform ECDFs as promised."""
    rng = np.random.default_rng(5)
    prob = 0.95
    band = ecdf_band(M, L, prob, rng, n_simulations=20_000)
    # ArviZ's implementation, with continuous uniforms evaluated at the same points (the
    # events {rank < i} and {U < i/(L+1)} have the same joint law)
    level = simulate_confidence_bands(M, 1, band.z, prob, 20_000, np.random.default_rng(6))
    lower, upper = get_pointwise_confidence_band(level, M, band.z)
    assert abs((1 - level) - band.pointwise) < 0.01
    assert np.mean(np.abs(band.lower - lower) <= 1.0 / M + 1e-12) > 0.9
    assert np.mean(np.abs(band.upper - upper) <= 1.0 / M + 1e-12) > 0.9
    # simultaneous coverage by simulation
    n_rep = 2000
    inside = 0
    for _ in range(n_rep):
        r = rng.integers(0, L + 1, size=M)
        ecdf = np.cumsum(np.bincount(r, minlength=L + 1))[:-1] / M
        inside += bool(np.all((ecdf >= band.lower) & (ecdf <= band.upper)))
    se = np.sqrt(prob * (1 - prob) / n_rep)
    assert abs(inside / n_rep - prob) < 4 * se + 0.01, inside / n_rep


def test_ecdf_statistic_and_test_agree_with_the_band():
    rng = np.random.default_rng(7)
    band = ecdf_band(M, L, 0.99, rng)
    for _ in range(50):
        r = rng.integers(0, L + 1, size=M)
        ecdf = np.cumsum(np.bincount(r, minlength=L + 1))[:-1] / M
        outside = not np.all((ecdf >= band.lower) & (ecdf <= band.upper))
        assert outside == (ecdf_statistic(r, L) < band.pointwise)


def test_histogram_band():
    low, high = histogram_band(1000, 20, 0.99)
    assert low < 50 < high
    assert scipy.stats.binom(1000, 0.05).cdf(high) >= 0.995


def test_bad_input():
    with pytest.raises(ValueError, match="divide"):
        chi_square_test(np.zeros(10, int), 49, 7)
    with pytest.raises(ValueError, match=r"0\.\.49"):
        ks_test(np.array([50]), 49, np.random.default_rng(0))
    with pytest.raises(ValueError, match="integers"):
        ecdf_statistic(np.array([0.5]), 49)
