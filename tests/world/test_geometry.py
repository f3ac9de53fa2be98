"""Sign conventions of the plane geometry."""

import numpy as np

from bayes_modirl.world.geometry import Walkway, advance, relative_polar


def test_positive_turn_is_left():
    xy, h = advance(np.zeros(2), 0.0, np.deg2rad(30), 1.0)
    assert xy[1] > 0 and h > 0


def test_bearing_positive_on_the_left():
    d, b = relative_polar(np.zeros(2), 0.0, np.array([1.0, 1.0]))
    assert np.isclose(d, np.sqrt(2)) and np.isclose(b, np.pi / 4)
    _, b = relative_polar(np.zeros(2), np.pi / 2, np.array([1.0, 1.0]))  # facing +y
    assert np.isclose(b, -np.pi / 4)  # now on the right


def test_straight_walkway_signed_distance():
    w = Walkway.straight(10, 2.0)
    rho, direction = w.locate(np.array([[3.0, 0.7], [3.0, -1.2], [-5.0, 0.5], [20.0, -0.5]]))
    assert np.allclose(rho, [0.7, -1.2, 0.5, -0.5])  # ends extended as rays
    assert np.allclose(direction, 0.0)
    assert w.on_walkway(np.array([[3.0, 0.9], [3.0, 1.1]])).tolist() == [True, False]


def test_polyline_walkway_left_is_positive():
    # Walk east 10 m, then north 10 m.
    w = Walkway(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), 1.0)
    rho, direction = w.locate(np.array([[5.0, 1.0], [9.0, 6.0], [11.0, 6.0]]))
    assert np.allclose(rho, [1.0, 1.0, -1.0])  # west of the north leg is its left
    assert np.allclose(direction, [0.0, np.pi / 2, np.pi / 2])
