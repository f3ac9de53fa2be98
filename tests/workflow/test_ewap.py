"""``bayes-modirl import ewap``: a crowd sequence into trajectories, layout and world, which
``encode`` then reads as they are; the real ETH sequence; bad files named by line."""

import numpy as np
import pandas as pd
import pytest

import bayes_modirl as bm
from bayes_modirl.errors import InputError
from bayes_modirl.workflow.cli import main
from bayes_modirl.workflow.ewap import (
    FRAMES_PER_SECOND,
    GOAL_RADIUS,
    PEDESTRIAN_RADIUS,
    WALL_RADIUS,
    import_ewap,
)
from bayes_modirl.world.encoders import encode_object
from bayes_modirl.world.worldfile import read_world

MAP = """<?xml version="1.0" encoding="utf-8"?>
<Trial xmlns="https://github.com/amiryanj/OpenTraj"><obstacles><obstacle><TrialObstacle>
<Lines><Line x1="0" y1="-2" x2="20" y2="-2" thickness="1" />
<Line x1="0" y1="6" x2="20" y2="6" thickness="1" /></Lines>
</TrialObstacle></obstacle></obstacles></Trial>
"""


def _sequence(folder, groups="1 2\n3 2\n"):
    """Four pedestrians, 6 frames (0.4 s) apart: 1 and 2 walk together along +x from x = 0,
    3 walks towards them from x = 30, 4 is seen three times only."""
    rows = []
    walkers = [(1, 0.0, 1.5, 0.0, 12), (2, 0.0, 1.5, 0.6, 12), (3, 30.0, -1.2, 1.0, 10)]
    for pid, x0, v, y, n in [*walkers, (4, 5.0, 1.0, 3.0, 3)]:
        for k in range(n):
            rows.append([780 + 6 * k, pid, x0 + v * 0.4 * k, 0.0, y, v, 0.0, 0.0])
    folder.mkdir(parents=True, exist_ok=True)
    np.savetxt(folder / "obsmat.txt", np.array(rows), fmt="%.7e")
    (folder / "map.xml").write_text(MAP)
    (folder / "destinations.txt").write_text("   1.0e+01   0.0e+00\n  -2.0e+01   1.0e+00\n")
    (folder / "groups.txt").write_text(groups)
    return folder


def test_a_sequence_becomes_files_that_encode_reads(tmp_path, capsys):
    seq = _sequence(tmp_path / "seq")
    out = tmp_path / "crowd"
    assert main(["import", "ewap", str(seq), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "4 pedestrians: 3 kept as subjects, 1 dropped (1 fewer than 5 samples)" in said
    assert sorted(p.name for p in out.iterdir()) == [
        "layout.csv", "pedestrians.csv", "trajectories.csv", "world.toml",
    ]  # fmt: skip
    traj = pd.read_csv(out / "trajectories.csv")
    assert list(traj["subject"].unique()) == ["P1", "P2", "P3"]
    p1 = traj[traj["subject"] == "P1"]
    np.testing.assert_allclose(p1["t"], (780 + 6 * np.arange(12)) / FRAMES_PER_SECOND)
    np.testing.assert_allclose(p1["x"], 0.6 * np.arange(12))
    peds = pd.read_csv(out / "pedestrians.csv", keep_default_na=False).set_index("subject")
    # groups "1 2" and "3 2" share pedestrian 2: one group of three
    assert peds.loc[["P1", "P2", "P3"], "group"].tolist() == ["G1"] * 3
    assert peds.loc["P4", "group"] == "" and peds.loc["P4", "reason"] == "fewer than 5 samples"
    # P1 ends at x = 6.6, 3.4 m from (10, 0): that destination; P3 ends 15.7 m from any:
    # its last sample
    assert peds.loc["P1", "destination"] == "destinations.txt"
    assert (peds.loc["P1", "destination_x"], peds.loc["P1", "destination_y"]) == (10.0, 0.0)
    assert peds.loc["P3", "destination"] == "last sample"
    assert peds.loc["P3", "destination_x"] == pytest.approx(30.0 - 1.2 * 0.4 * 9)
    lay = pd.read_csv(out / "layout.csv", keep_default_na=False)
    walls = lay[lay["kind"] == "wall"]
    assert walls[["x", "y", "x2", "y2"]].astype(float).values.tolist() == [
        [0, -2, 20, -2], [0, 6, 20, 6],
    ]  # fmt: skip
    assert (walls["subject"] == "").all()
    goals = lay[lay["kind"] == "goal"]
    assert goals["subject"].tolist() == ["P1", "P2", "P3"]
    tracks = lay[lay["kind"] == "pedestrian"]
    assert len(tracks) == 12 + 12 + 10 + 3 and (tracks["subject"] == "").all()  # P4 is seen
    world = read_world(out / "world.toml")
    assert world.module_names == ("goal", "wall", "pedestrian")
    assert world.step_length == 0.6 and world.module("goal").radius == GOAL_RADIUS
    assert world.module("pedestrian").companions == "exclude"
    assert (world.module("pedestrian").radius, world.module("wall").radius) == (0.5, 0.3)
    # encode runs on them as they are: P1 sees the wall 2 m to its right, its destination
    # ahead (reached within a metre), and of the others only P4 (P2 and P3 are its
    # companions) while P4 is recorded
    steps = tmp_path / "steps.csv"
    files = [str(out / name) for name in ("trajectories.csv", "layout.csv")]
    assert main(["encode", *files, "--world", str(out / "world.toml"), "--out", str(steps)]) == 0
    s = pd.read_csv(steps)
    p1 = s[s["subject"] == "P1"]
    k = np.arange(1, len(p1) + 1)  # the steps start at the second sample (no heading given)
    x, t, zero = 0.6 * k, 0.4 * k, 0.0 * k
    wall = zero + 2 - (WALL_RADIUS - 0.2)  # (seen nearer by its contact radius)
    np.testing.assert_array_equal(p1["s_wall"], encode_object(wall, zero - np.pi / 2, world))
    seen = np.where(x < 10 - GOAL_RADIUS - 0.6, 10 - x - (GOAL_RADIUS - 0.2), np.inf)
    np.testing.assert_array_equal(p1["s_goal"], encode_object(seen, zero, world))
    p4 = np.stack([5.0 + 1.0 * t - x, 3.0 + zero], axis=1)
    d4 = np.where(t <= 0.8, np.hypot(*p4.T) - (PEDESTRIAN_RADIUS - 0.2), np.inf)
    b4 = np.where(t <= 0.8, np.arctan2(p4[:, 1], p4[:, 0]), 0.0)
    np.testing.assert_array_equal(p1["s_pedestrian"], encode_object(d4, b4, world))


def test_without_walls_the_world_and_the_layout_have_none(tmp_path, capsys):
    """``--no-walls``: no wall module, no wall rows, map.xml not needed; encode reads the
    files as they are, with the same goal and pedestrian states as with the walls."""
    seq = _sequence(tmp_path / "seq")
    both = import_ewap(seq, tmp_path / "with")
    (seq / "map.xml").unlink()
    out = tmp_path / "without"
    assert main(["import", "ewap", str(seq), "--out", str(out), "--no-walls"]) == 0
    world = read_world(out / "world.toml")
    assert world.module_names == ("goal", "pedestrian") and both.world.module_names == (
        "goal", "wall", "pedestrian",
    )  # fmt: skip
    assert "the walls" not in (out / "world.toml").read_text().split("\n", 2)[1]
    lay = pd.read_csv(out / "layout.csv", keep_default_na=False)
    assert "wall" not in set(lay["kind"]) and len(lay) == 3 + 37
    states = {}
    for name in ("with", "without"):
        folder = tmp_path / name
        steps, _ = bm.encode_files(folder / "trajectories.csv", folder / "layout.csv",
                                   read_world(folder / "world.toml"))  # fmt: skip
        states[name] = steps
    for col in ("s_goal", "s_pedestrian", "action"):
        assert states["with"][col].tolist() == states["without"][col].tolist()
    assert "s_wall" not in states["without"]


def test_with_speeds_each_annotation_interval_is_a_step_of_speed_and_turn(tmp_path, capsys):
    """``--speeds``: the world's actions are a stop and every turn at each moving speed, its
    steps one annotation interval (0.4 s) long; encode reads P1's 1.5 m/s straight walk as
    the fastest speed straight ahead, in the states of the import without speeds; one speed
    is one error."""
    seq = _sequence(tmp_path / "seq")
    plain = import_ewap(seq, tmp_path / "plain")
    out = tmp_path / "speeds"
    assert main(["import", "ewap", str(seq), "--out", str(out), "--speeds", "0", "0.7", "1.4"]) == 0
    assert "speeds 0, 0.7, 1.4 m/s in steps of 0.4 s (11 actions)" in capsys.readouterr().out
    world = read_world(out / "world.toml")
    assert world.speeds == (0.0, 0.7, 1.4) and world.step_seconds == 0.4
    assert world.module_names == plain.world.module_names
    steps = {}
    for name in ("plain", "speeds"):
        folder = tmp_path / name
        steps[name], _ = bm.encode_files(folder / "trajectories.csv", folder / "layout.csv",
                                         read_world(folder / "world.toml"))  # fmt: skip
    # P1 and P2 walk one step length (0.6 m) per interval, so arc length and time give the
    # same steps (P3, at 0.48 m per interval, has more steps in time)
    a, b = (steps[n][steps[n]["subject"].isin(["P1", "P2"])] for n in ("plain", "speeds"))
    for col in ("s_goal", "s_wall", "s_pedestrian"):
        assert a[col].tolist() == b[col].tolist()
    in_time, in_length = ((steps[n]["subject"] == "P3").sum() for n in ("speeds", "plain"))
    assert in_time > in_length
    p1 = b[b["subject"] == "P1"]
    assert {world.action_labels[k] for k in p1["action"]} == {"+0° at 1.4 m/s"}
    bad = ["import", "ewap", str(seq), "--out", str(tmp_path / "bad"), "--speeds", "0.7"]
    assert main(bad) != 0
    assert "speeds: invalid world configuration: speeds needs at least two" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "bad").exists()


def test_the_eth_sequence(tmp_path):
    result = import_ewap(bm.ETH_DIR, tmp_path)
    p = result.pedestrians
    assert len(p) == 360 and result.kept + (~p["kept"]).sum() == 360
    assert 300 < result.kept < 360
    assert result.world.step_length == pytest.approx(0.59)  # the median 0.59 m per 0.4 s
    # groups.txt: lines sharing a pedestrian are one group
    assert p.loc[p["subject"].isin(["P237", "P238", "P241", "P242"]), "group"].nunique() == 1
    lay = pd.read_csv(tmp_path / "layout.csv", keep_default_na=False)
    assert (lay["kind"] == "wall").sum() == 4
    assert lay.loc[lay["kind"] == "pedestrian", "id"].nunique() == 360
    said = str(result)
    assert f"360 pedestrians: {result.kept} kept as subjects" in said
    near = int((p["kept"] & (p["destination"] == "destinations.txt")).sum())
    assert f"destinations: {near} the nearest of destinations.txt" in said


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("obsmat.txt", "780 1 0.0 0.0 1.0\n", r"obsmat.txt, line 1: expected 8 numbers, got 5"),
        (
            "obsmat.txt",
            "780 1 0 0 0 0 0 0\n786 1 a 0 0 0 0 0\n",
            r"obsmat.txt, line 2: expected numbers",
        ),
        (
            "obsmat.txt",
            "780 1 0 0 0 0 0 0\n780 1 1 0 0 0 0 0\n",
            r"line 2: pedestrian 1 is annotated twice",
        ),
        ("destinations.txt", "1 2\n3\n", r"destinations.txt, line 2: expected 2 numbers"),
        ("groups.txt", "1 2\n1 x\n", r"groups.txt, line 2: expected pedestrian ids"),
        ("groups.txt", "1 99\n", r"groups.txt, line 1: pedestrian 99 is not in obsmat.txt"),
        ("map.xml", "<Trial><Line x1='0'/>", r"map.xml, line 1: not well-formed"),
    ],
)
def test_a_bad_file_is_named_with_its_line(tmp_path, name, text, message):
    seq = _sequence(tmp_path / "seq")
    (seq / name).write_text(text)
    with pytest.raises(InputError, match=message):
        import_ewap(seq, tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_missing_file_is_named(tmp_path):
    seq = _sequence(tmp_path / "seq")
    (seq / "map.xml").unlink()
    with pytest.raises(InputError, match=r"no map\.xml"):
        import_ewap(seq, tmp_path / "out")
