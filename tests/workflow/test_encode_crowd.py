"""``layout.csv`` with walls, moving objects, groups and rows shared by every subject of a
trial: encoded steps against distances and bearings computed by hand; its errors."""

import numpy as np
import pandas as pd
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.encode import encode_files
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import encode_object
from bayes_modirl.world.modules import ObjectModule

GOAL = ObjectModule("goal", objects="goal", kind="collect", radius=1.0)
WALL = ObjectModule("wall", objects="wall", kind="avoid")


def _world(companions: str) -> WorldConfig:
    ped = ObjectModule("pedestrian", objects="pedestrian", kind="avoid", companions=companions)
    return WorldConfig(step_length=0.5, modules=(GOAL, WALL, ped))


def _crowd(folder):
    """P1 walks along +x at 0.5 m/s, its companion P2 half a metre to its left, and P3
    comes towards them at 1 m/s; a wall 2 m to their right; each its own destination."""
    t = np.arange(15.0)
    walks = {"P1": (0.5 * t, 0 * t), "P2": (0.5 * t, 0.5 + 0 * t)}
    traj = pd.concat(
        pd.DataFrame({"subject": s, "trial": 1, "t": t, "x": x, "y": y})
        for s, (x, y) in walks.items()
    )
    tracks = {**walks, "P3": (10.0 - t[:11], 0 * t[:11])}
    groups = {"P1": "g1", "P2": "g1", "P3": ""}
    rows = [dict(subject="", trial=1, kind="wall", x=-1, y=-2, x2=10, y2=-2)]
    rows += [dict(subject="P1", trial=1, kind="goal", x=7, y=0)]
    rows += [dict(subject="P2", trial=1, kind="goal", x=7, y=0.5)]
    for name, (x, y) in tracks.items():
        track = dict(subject="", trial=1, kind="pedestrian", id=name, group=groups[name])
        rows += [{**track, "x": a, "y": b, "t": c} for c, a, b in zip(t, x, y, strict=False)]
    cols = ["subject", "trial", "kind", "x", "y", "x2", "y2", "t", "id", "group"]
    traj.to_csv(folder / "trajectories.csv", index=False)
    pd.DataFrame(rows, columns=cols).to_csv(folder / "layout.csv", index=False)
    return folder


def test_each_walker_sees_its_goal_the_wall_and_the_others_where_they_are(tmp_path):
    folder = _crowd(tmp_path)
    steps = {
        c: encode_files(folder / "trajectories.csv", folder / "layout.csv", _world(c))[0]
        for c in ("exclude", "include")
    }
    p1 = steps["exclude"][steps["exclude"]["subject"] == "P1"]
    # resampled every 0.5 m (= 1 s); without a heading, the steps start at the second point
    k = np.arange(1, 1 + len(p1))
    x, zero = 0.5 * k, 0.0 * k
    # the goal seen 0.8 m nearer (reached within 1 m, not 0.2 m), and gone after the step
    # that ends within that metre (the step from 6 m to 6.5 m)
    goal_d = np.where(x <= 6.0, np.maximum(7.0 - x - 0.8, 0.0), np.inf)
    goal = encode_object(goal_d, zero, _world("exclude"))
    wall = encode_object(2.0 + zero, zero - np.pi / 2, _world("exclude"))
    # P3 at 10 - t while it is recorded (t <= 10 s), ahead and then behind; P1 is not seen
    ahead = 10.0 - k - x
    seen = k <= 10  # (not there: the farthest bin at bearing 0)
    p3_d = np.where(seen, np.abs(ahead), np.inf)
    p3 = encode_object(p3_d, np.where(seen & (ahead < 0), np.pi, 0.0), _world("exclude"))
    np.testing.assert_array_equal(p1["s_goal"], goal)
    np.testing.assert_array_equal(p1["s_wall"], wall)
    np.testing.assert_array_equal(p1["s_pedestrian"], p3)
    # with its companion included, P2 half a metre to the left is the nearest
    p1_all = steps["include"][steps["include"]["subject"] == "P1"]
    p3_nearer = p3_d < 0.5
    near_bearing = np.where(p3_nearer, np.where(ahead >= 0, 0.0, np.pi), np.pi / 2)
    near = encode_object(np.minimum(0.5, p3_d), near_bearing, _world("include"))
    np.testing.assert_array_equal(p1_all["s_pedestrian"], near)
    # P2's own destination, half a metre to the left of P1's
    p2 = steps["exclude"][steps["exclude"]["subject"] == "P2"]
    np.testing.assert_array_equal(p2["s_goal"], goal)
    assert np.isinf(goal_d).sum() == 1  # (the walk goes on past its goal)


@pytest.mark.parametrize(
    ("row", "column", "text"),
    [
        (dict(kind="wall", x=0, y=0, x2=1), "x2", "both ends"),
        (dict(kind="pedestrian", x=0, y=0, t=1.0), "id", "needs the object's id"),
        (dict(kind="wall", x=0, y=0, x2=1, y2=1, t=2.0, id="a"), "t", "not both"),
    ],
)
def test_a_bad_row_is_named(tmp_path, row, column, text):
    folder = _crowd(tmp_path)
    lay = pd.read_csv(folder / "layout.csv", dtype=str, keep_default_na=False)
    bad = pd.DataFrame([{**dict.fromkeys(lay.columns, ""), "subject": "", "trial": "1", **row}])
    pd.concat([lay, bad.astype(str)], ignore_index=True).to_csv(folder / "layout.csv", index=False)
    line = len(lay) + 2
    with pytest.raises(InputError, match=rf"layout.csv, line {line}, column '{column}': .*{text}"):
        encode_files(folder / "trajectories.csv", folder / "layout.csv", _world("exclude"))


def test_moving_objects_need_the_walkers_times(tmp_path):
    folder = _crowd(tmp_path)
    traj = pd.read_csv(folder / "trajectories.csv").drop(columns="t")
    traj.to_csv(folder / "trajectories.csv", index=False)
    with pytest.raises(InputError, match="subject P1, trial 1: objects of its layout move"):
        encode_files(folder / "trajectories.csv", folder / "layout.csv", _world("exclude"))
