"""Walls, moving objects, companions and a reach radius, against distances and bearings
computed by hand (world layer: :mod:`bayes_modirl.world.layout` and the object module)."""

import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import encode_object
from bayes_modirl.world.layout import Layout, Tracks, nearest_on_segments, scene_objects
from bayes_modirl.world.modules import ObjectModule, Scene, module_from_dict
from bayes_modirl.world.trajectory import encode_steps

CFG = WorldConfig()


def _scene(layout, xy, heading, times=None, subject=None, kinds=("wall",)):
    xy = np.asarray(xy, float)
    objects, alive, companion = scene_objects(layout, kinds, xy, times, subject)
    return Scene(xy, np.asarray(heading, float), objects, alive, (), None, companion)


def test_a_wall_is_seen_at_its_nearest_point():
    # a wall 1 m to the right of the x axis, from x = 0 to x = 10
    wall = Layout(None, segments={"wall": [[[0.0, -1.0], [10.0, -1.0]]]})
    module = ObjectModule("wall", objects="wall", kind="avoid")
    xy = [[2.0, 0.0], [12.0, 0.0], [-3.0, -1.0]]
    heading = [0.0, 0.0, np.pi / 2]
    s = module.observe(_scene(wall, xy, heading), CFG)
    # beside the wall: straight to the right; past its end: its end; in line: its start
    d = np.array([1.0, np.hypot(2.0, 1.0), 3.0])
    bearing = np.array([-np.pi / 2, np.arctan2(-1.0, -2.0), -np.pi / 2])
    np.testing.assert_array_equal(s, encode_object(d, bearing, CFG))
    # the nearest of several segments, and a zero-length one is its point
    feet = nearest_on_segments(
        np.array([[0.0, 0.0]]), np.array([[[5, 5], [5, -5]], [[1, 1], [1, 1]]], float)
    )
    np.testing.assert_allclose(feet, [[[5.0, 0.0], [1.0, 1.0]]])


def test_a_moving_object_is_where_it_is_at_each_decision():
    # coming towards the walker along the x axis at 1 m/s from x = 10, recorded every 2 s
    t = np.arange(0.0, 12.0, 2.0)
    track = Tracks.from_samples(["P2"] * len(t), t, np.stack([10.0 - t, 0 * t], axis=1))
    lay = Layout(None, tracks={"pedestrian": track})
    # the walker walks at 1 m/s along +x: the distance falls by 2 m per second
    times = np.array([0.0, 1.0, 2.5, 4.0])
    xy = np.stack([times, 0 * times], axis=1)
    objects, alive, _ = scene_objects(lay, ["pedestrian"], xy, times)
    np.testing.assert_allclose(objects["pedestrian"][:, 0], np.stack([10 - times, 0 * times], 1))
    module = ObjectModule("pedestrian", objects="pedestrian", kind="avoid")
    scene = _scene(lay, xy, np.zeros(4), times, kinds=("pedestrian",))
    d = 10.0 - 2 * times
    np.testing.assert_array_equal(module.observe(scene, CFG), encode_object(d, 0 * d, CFG))
    # before its first sample and after its last it is not there: the farthest bin
    objects, alive, _ = scene_objects(lay, ["pedestrian"], xy[:2], np.array([-1.0, 10.5]))
    assert not alive["pedestrian"].any()
    far = module.observe(_scene(lay, xy[:2], [0, 0], [-1.0, 10.5], kinds=("pedestrian",)), CFG)
    np.testing.assert_array_equal(far, encode_object(np.full(2, np.inf), np.zeros(2), CFG))
    with pytest.raises(InputError, match="need times"):
        scene_objects(lay, ["pedestrian"], xy, None)


def test_the_walkers_own_track_and_its_companions():
    t = np.array([0.0, 10.0])
    line = np.array([[1.0, 0.0], [1.0, 0.0]])
    tracks = Tracks.from_samples(
        ["P1", "P1", "P2", "P2", "P3", "P3"],
        np.tile(t, 3),
        np.concatenate([0.0 * line, line, 3 * line]),  # P1 at 0 m, P2 at 1 m, P3 at 3 m
    )
    lay = Layout(None, tracks={"pedestrian": tracks}, groups={"P1": "g1", "P2": "g1"})
    xy, times = np.zeros((1, 2)), np.array([5.0])
    seen = {}
    for companions in ("include", "exclude", "only"):
        module = ObjectModule("p", objects="pedestrian", kind="avoid", companions=companions)
        scene = _scene(lay, xy, [0.0], times, subject="P1", kinds=("pedestrian",))
        seen[companions] = module.observe(scene, CFG)
    # P1 does not see itself; P2 (its group) is the nearest other, P3 the nearest stranger
    one, three = (encode_object(np.array([d]), np.zeros(1), CFG) for d in (1.0, 3.0))
    assert seen["include"] == one and seen["only"] == one and seen["exclude"] == three
    # the module keys round-trip through a world file's table
    m = ObjectModule("p", objects="pedestrian", kind="avoid", companions="exclude")
    assert module_from_dict(m.to_dict()) == m
    with pytest.raises(InputError, match="companions must be"):
        ObjectModule("p", objects="pedestrian", companions="others")


def test_a_destination_is_reached_within_its_radius():
    goal = ObjectModule("goal", objects="goal", kind="collect", radius=1.0)
    cfg = WorldConfig(modules=(goal,))
    assert cfg.reach("goal") == 1.0 and WorldConfig().reach("target") == CFG.contact_radius
    assert module_from_dict(goal.to_dict()) == goal
    lay = Layout(None, {"goal": [[3.0, 0.0]]}, segments={"wall": [[[0, 5], [1, 5]]]})
    # walking along +x towards the goal: 3 m away is 2.2 m as seen, 0.8 m away is contact
    pos = np.array([[0.0, 0.0], [2.2, 0.0], [2.4, 0.0]])
    enc = encode_steps(pos, np.zeros(3), np.zeros(3, int), pos + np.array([0.2, 0.0]), lay, cfg)
    seen = np.array([3.0 - 0.8, 0.0, 0.0])
    expected = encode_object(seen, np.zeros(3), cfg)
    # the goal is touched at the end of the second step (2.4 m: within 1 m), then gone
    expected[2] = encode_object(np.array([np.inf]), np.zeros(1), cfg)[0]
    np.testing.assert_array_equal(enc.states[:, 0], expected)
    with pytest.raises(InputError, match="radius must be"):
        ObjectModule("goal", objects="goal", radius=-1.0)
