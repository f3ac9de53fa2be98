"""One seed of the free-γ acceptance study (``benchmarks/gamma_study.py`` runs ten)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.gamma_study import TRUE_W, run_seed


@pytest.fixture(scope="module")
def result():
    return run_seed(1, draws=400, warmup=300)


def test_free_gamma_covers_the_weights_and_the_informed_gammas(result):
    assert all(result["w_in"]), result
    assert result["gamma_in"][0] and result["gamma_in"][2], result


def test_obstacle_gamma_stays_near_its_prior_and_is_warned(result):
    assert result["obstacle_sd_ratio"] > 0.5
    assert "obstacle" in result["weak"]
    assert "target" not in result["weak"] and "walkway" not in result["weak"]


def test_fixed_gamma_is_biased_and_loo_prefers_free_gamma(result):
    bias = np.asarray(result["w_fixed"]) - np.asarray(TRUE_W)
    # gamma 0.9 instead of (0.6, 0.95, 0.8): the obstacle's weight is inflated by more than
    # 0.15 and the target's and walkway's deflated
    assert bias[1] > 0.15 and bias[0] < 0 and bias[2] < 0, bias
    assert result["loo_best"] == "free gamma"
    assert result["elpd_diff"] < -2 * result["dse"]
