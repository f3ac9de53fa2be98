"""State encoders against hand-computed values of the paper's formulas (§5)."""

import numpy as np
import pytest

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import (
    encode_object,
    encode_walkway,
    heading_bin,
    object_distance_bin,
    object_distance_edges,
    walkway_distance_bin,
    walkway_distance_edges,
)
from bayes_modirl.world.mdp import sample_in_states

CFG = WorldConfig()


@pytest.mark.parametrize(
    ("d", "expected"),
    [
        (0.0, 0),  # contact
        (0.199, 0),  # contact: d < 0.2 m
        (0.2, 1),  # ceil(10 (1 - 2^-0.1)) = ceil(0.670)
        (0.5, 2),  # ceil(10 (1 - 2^-0.25)) = ceil(1.591)
        (1.0, 3),  # ceil(2.929)
        (3.0, 7),  # ceil(10 (1 - 2^-1.5)) = ceil(6.464)
        (5.0, 9),  # ceil(8.232)
        (100.0, 10),
        (np.inf, 10),  # no object left: the farthest bin
    ],
)
def test_object_distance_bins(d, expected):
    assert object_distance_bin(d, CFG) == expected


@pytest.mark.parametrize(
    ("deg", "expected"),
    [
        (0.0, 5),
        (4.0, 5),  # centre bin is ±4.545°
        (5.0, 6),
        (-5.0, 4),
        (-40.0, 1),
        (49.9, 10),
        (50.0, 10),
        (-50.0, 0),
        (75.0, 10),  # clipped beyond +50°
        (-120.0, 0),  # clipped beyond -50°
        (179.0, 10),
        (-179.0, 0),
        (360.0 + 20.0, 7),  # wrapped first: 20° -> floor(70 / 9.09) = 7
    ],
)
def test_heading_bins(deg, expected):
    assert heading_bin(np.deg2rad(deg), CFG) == expected


@pytest.mark.parametrize(
    ("rho", "expected"),
    [
        (0.0, 5),  # ceil(5.5) = 6 -> index 5
        (0.2, 5),  # ceil(11 (0.5 + 0.5 (1 - 2^-0.1))) = ceil(5.87)
        (0.5, 6),  # ceil(6.376) = 7
        (-0.5, 4),  # ceil(4.624) = 5
        (2.0, 8),  # ceil(11 (0.5 + 0.25)) = ceil(8.25) = 9
        (-2.0, 2),  # ceil(2.75) = 3
        (10.0, 10),  # ceil(10.83) = 11
        (-10.0, 0),  # ceil(0.17) = 1
    ],
)
def test_walkway_distance_bins_both_sides(rho, expected):
    assert walkway_distance_bin(rho, CFG) == expected


def test_walkway_bins_mirror_symmetric():
    rho = np.random.default_rng(0).uniform(0.01, 8, 1000)
    assert np.all(walkway_distance_bin(rho, CFG) + walkway_distance_bin(-rho, CFG) == 10)


def test_state_index_layout():
    # distance bin × 11 + heading bin
    assert encode_object(0.1, 0.0, CFG) == 5
    assert encode_object(1.0, np.deg2rad(-60), CFG) == 3 * 11 + 0
    assert encode_walkway(0.0, np.deg2rad(30), CFG) == 5 * 11 + 8
    assert CFG.n_states == 121 and CFG.n_actions == 5


@pytest.mark.parametrize("module", ["target", "obstacle", "walkway"])
def test_bin_edges_invert_the_encoders(module):
    states = np.repeat(np.arange(CFG.n_states), 50)
    cont = sample_in_states(module, states, CFG, np.random.default_rng(1))
    enc = encode_walkway if module == "walkway" else encode_object
    assert np.array_equal(enc(cont[:, 0], cont[:, 1], CFG), states)


def test_edges_are_monotone():
    for e in (object_distance_edges(CFG), walkway_distance_edges(CFG)):
        assert np.all(e[:, 1] > e[:, 0])
        assert np.allclose(e[1:, 0], e[:-1, 1])
