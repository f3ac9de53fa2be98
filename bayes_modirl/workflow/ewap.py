"""Import of crowd recordings in the layout of the ETH/UCY "EWAP" sequences (Pellegrini et
al. 2009, as distributed in the OpenTraj collection) into the package's files.

A sequence folder holds

* ``obsmat.txt``: one row per pedestrian and annotated frame, ``frame, id, x, z, y, vx, vz,
  vy`` (metres, m/s; ``z`` unused), frames 6 apart per 0.4 s;
* ``map.xml``: the scene's walls, ``<Line x1= y1= x2= y2=>`` in the same coordinates;
* ``destinations.txt``: the points people walk to, ``x y`` per line;
* ``groups.txt`` (optional): pedestrians walking together, one group of ids per line.

:func:`import_ewap` writes

* ``trajectories.csv``: one subject ``P<id>`` per pedestrian kept, one trial (the sequence);
* ``layout.csv``: the walls (``wall`` rows with both ends), each kept pedestrian's own
  destination (a ``goal`` row of its subject), and every pedestrian's track (``pedestrian``
  rows with ``t``, ``id`` and ``group``, shared by every subject), so that each walker sees
  the others where they are and never itself;
* ``world.toml``: modules ``goal`` (collect, reached within :data:`GOAL_RADIUS`), ``wall``
  (avoid, in contact within :data:`WALL_RADIUS`) and ``pedestrian`` (avoid, in contact
  within :data:`PEDESTRIAN_RADIUS`, companions left out), and one model step per annotation
  interval (the step length is the median distance walked per interval);
* ``pedestrians.csv``: per pedestrian its samples, group, destination and where that came
  from, and whether it was kept (and why not).

Groups that share a pedestrian are merged (the companions of a walker are everyone linked to
it by a line of ``groups.txt``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.files import staged_folder, write_text
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.modules import ObjectModule
from bayes_modirl.world.worldfile import world_toml

__all__ = [
    "DESTINATION_NEAR",
    "ETH_DIR",
    "FRAMES_PER_SECOND",
    "GOAL_RADIUS",
    "MIN_SAMPLES",
    "PEDESTRIAN_RADIUS",
    "WALL_RADIUS",
    "EwapImport",
    "crowd_world",
    "import_ewap",
    "read_obsmat",
]


def _eth_dir() -> Path:
    folder = resources.files("bayes_modirl").joinpath("data", "crowds", "eth")
    return folder if isinstance(folder, Path) else Path(str(folder))


#: The ETH sequence shipped with the package (read only): ``obsmat.txt``, ``map.xml``,
#: ``destinations.txt``, ``groups.txt`` (source and licence: ``data/crowds/README.md``).
ETH_DIR: Path = _eth_dir()
#: Video frames per second of the annotations' frame numbers (6 frames per 0.4 s).
FRAMES_PER_SECOND = 15.0
#: Fewest samples a pedestrian needs to be kept as a subject (fewer give no steps to fit).
MIN_SAMPLES = 5
#: A destination of ``destinations.txt`` is a pedestrian's when it lies within this
#: distance (m) of the pedestrian's last sample; otherwise the last sample is.
DESTINATION_NEAR = 5.0
#: The goal module's reach (m): a destination counts as reached within this distance.
GOAL_RADIUS = 1.0
#: Contact (m) of the ``pedestrian`` module: two people's centres this close touch
#: (shoulders are about 0.45 m wide). At the world's default 0.2 m the module's values
#: differ across actions on 9 % of the ETH steps, at 0.5 m on 18 %.
PEDESTRIAN_RADIUS = 0.5
#: Contact (m) of the ``wall`` module: a walker's shoulder at the wall.
WALL_RADIUS = 0.3
#: The trial name of the one sequence.
TRIAL = "1"


@dataclass(frozen=True)
class EwapImport:
    """What :func:`import_ewap` wrote and decided.

    Attributes
    ----------
    out
        The folder written.
    pedestrians
        One row per pedestrian of the sequence: ``subject, samples, seconds, group,
        destination_x, destination_y, destination, kept, reason``.
    world
        The world written to ``world.toml``.
    """

    out: Path
    pedestrians: pd.DataFrame
    world: WorldConfig

    @property
    def kept(self) -> int:
        """Pedestrians kept as subjects."""
        return int(self.pedestrians["kept"].sum())

    def __str__(self) -> str:
        p = self.pedestrians
        dropped = p[~p["kept"]]
        kept = p[p["kept"]]
        near = int((kept["destination"] == "destinations.txt").sum())
        text = (
            f"imported {len(p)} pedestrians: {self.kept} kept as subjects"
            + (f", {len(dropped)} dropped ({_counts(dropped['reason'])})" if len(dropped) else "")
            + f"; destinations: {near} the nearest of destinations.txt (within "
            f"{DESTINATION_NEAR:g} m of the last sample), {len(kept) - near} the last sample; "
            f"{int(kept['group'].ne('').sum())} kept pedestrians walk in a group; one model "
            f"step per annotation interval: step_length = {self.world.step_length:g} m"
            + (
                f", speeds {', '.join(f'{v:g}' for v in self.world.speeds)} m/s in steps of "
                f"{self.world.step_seconds:g} s ({self.world.n_actions} actions)"
                if self.world.speeds
                else ""
            )
        )
        return (
            text
            + f"\nwrote {self.out}/ (trajectories.csv, layout.csv, world.toml, pedestrians.csv)"
        )


def _counts(reasons: pd.Series) -> str:
    return ", ".join(f"{n} {r}" for r, n in reasons.value_counts().items())


def _numbers(path: Path, columns: int | None) -> list[tuple[int, list[float]]]:
    """The numeric rows of a whitespace-separated text file, with their line numbers."""
    rows = []
    for i, line in enumerate(path.read_text().splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise InputError(f"{path}, line {i}: expected numbers, got {line.strip()!r}") from None
        if columns is not None and len(values) != columns:
            raise InputError(f"{path}, line {i}: expected {columns} numbers, got {len(values)}")
        if not np.all(np.isfinite(values)):
            raise InputError(f"{path}, line {i}: a value is not a finite number")
        rows.append((i, values))
    return rows


def read_obsmat(path: Path | str) -> pd.DataFrame:
    """The annotations of ``obsmat.txt``: ``subject, t, x, y`` in time order per pedestrian.

    Raises
    ------
    InputError
        Naming the file and line of a row that is not 8 numbers, or of a pedestrian annotated
        twice in one frame.
    """
    path = Path(path)
    rows = _numbers(path, 8)
    if not rows:
        raise InputError(f"{path}: no annotations")
    lines = np.array([i for i, _ in rows])
    a = np.array([v for _, v in rows])
    ids = a[:, 1]
    if np.any(ids != np.round(ids)):
        i = int(np.flatnonzero(ids != np.round(ids))[0])
        raise InputError(f"{path}, line {lines[i]}: the pedestrian id must be a whole number")
    df = pd.DataFrame(
        {
            "subject": [f"P{int(i)}" for i in ids],
            "t": np.round(a[:, 0] / FRAMES_PER_SECOND, 6),
            "x": a[:, 2],
            "y": a[:, 4],
            "line": lines,
        }
    )
    twice = df.duplicated(["subject", "t"])
    if twice.any():
        r = df[twice].iloc[0]
        raise InputError(
            f"{path}, line {r['line']}: pedestrian {r['subject'][1:]} is annotated twice in "
            f"frame {a[int(np.flatnonzero(twice)[0]), 0]:g}"
        )
    # pedestrians in the order of their ids, each one's samples in time order
    return df.iloc[np.lexsort((df["t"].to_numpy(), ids))].drop(columns="line")


def _walls(path: Path) -> np.ndarray:
    """The ``<Line>`` segments of ``map.xml``, shape (K, 2, 2)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise InputError(f"{path}, line {e.position[0]}: not well-formed XML ({e})") from None
    out = []
    for el in root.iter():
        if el.tag.rsplit("}", 1)[-1] != "Line":
            continue
        try:
            out.append(
                [[float(el.attrib[k]) for k in pair] for pair in (("x1", "y1"), ("x2", "y2"))]
            )
        except (KeyError, ValueError):
            raise InputError(
                f"{path}: a <Line> needs numeric x1, y1, x2, y2 attributes, got {el.attrib}"
            ) from None
    return np.asarray(out, float).reshape(-1, 2, 2)


def _groups(path: Path, known: set[str]) -> dict[str, str]:
    """Pedestrian → group name; groups sharing a pedestrian are merged (union-find)."""
    if not path.exists():
        return {}
    parent: dict[str, str] = {}

    def root(a: str) -> str:
        while parent.setdefault(a, a) != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, line in enumerate(path.read_text().splitlines(), start=1):
        names = line.split()
        if not names:
            continue
        if not all(n.isdigit() for n in names):
            raise InputError(f"{path}, line {i}: expected pedestrian ids, got {line.strip()!r}")
        members = [f"P{int(n)}" for n in names]
        unknown = [m for m in members if m not in known]
        if unknown:
            raise InputError(f"{path}, line {i}: pedestrian {unknown[0][1:]} is not in obsmat.txt")
        for m in members[1:]:
            parent[root(m)] = root(members[0])
    components: dict[str, list[str]] = {}
    for m in parent:
        components.setdefault(root(m), []).append(m)
    out = {}
    for k, members in enumerate(
        sorted(
            (c for c in components.values() if len(c) > 1), key=lambda c: min(_num(m) for m in c)
        )
    ):
        for m in members:
            out[m] = f"G{k + 1}"
    return out


def _num(subject: str) -> int:
    return int(subject[1:])


def crowd_world(
    step_length: float,
    walls: bool = True,
    speeds: Sequence[float] | None = None,
    step_seconds: float | None = None,
) -> WorldConfig:
    """The crowd's world: ``goal`` (collect, reached within :data:`GOAL_RADIUS`), ``wall``
    and ``pedestrian`` (avoid, in contact within :data:`WALL_RADIUS` and
    :data:`PEDESTRIAN_RADIUS`; a walker's companions left out), no walkway.

    Parameters
    ----------
    step_length
        Metres per model step (one annotation interval's walk).
    walls
        Whether the world has the ``wall`` module.
    speeds, step_seconds
        Walking speeds (m/s) as part of the action and the duration of a model step (one
        annotation interval), or ``None``: one speed (``WorldConfig.speeds``).
    """
    wall = ObjectModule("wall", objects="wall", kind="avoid", radius=WALL_RADIUS)
    modules = (
        ObjectModule("goal", objects="goal", kind="collect", radius=GOAL_RADIUS),
        *((wall,) if walls else ()),
        ObjectModule(
            "pedestrian",
            objects="pedestrian",
            kind="avoid",
            companions="exclude",
            radius=PEDESTRIAN_RADIUS,
        ),
    )
    return WorldConfig(
        step_length=float(step_length), modules=modules, speeds=tuple(speeds or ()),
        step_seconds=step_seconds if speeds else None,
    )  # fmt: skip


def import_ewap(
    sequence: Path | str,
    out: Path | str,
    *,
    min_samples: int = MIN_SAMPLES,
    near: float = DESTINATION_NEAR,
    walls: bool = True,
    speeds: Sequence[float] | None = None,
) -> EwapImport:
    """Convert an EWAP sequence folder into ``trajectories.csv``, ``layout.csv``,
    ``world.toml`` and ``pedestrians.csv`` (see the module's description).

    Parameters
    ----------
    sequence
        The folder with ``obsmat.txt``, ``map.xml``, ``destinations.txt`` (and optionally
        ``groups.txt``).
    out
        Folder to write (created; the files appear together or not at all).
    min_samples
        Pedestrians with fewer samples, or who walk less than three model steps, are not
        subjects (they stay in every other walker's scene).
    near
        A destination within this distance (m) of a pedestrian's last sample is its goal;
        otherwise its last sample is.
    walls
        ``False``: neither the ``wall`` module nor the walls' rows (for scenes whose walls
        no one comes near: on ETH the wall module tells the actions apart on 0.1 % of the
        steps, and the hierarchical fit converges only without it; docs/crowds.md).
    speeds
        Walking speeds (m/s) as part of the action, e.g. ``(0, 0.7, 1.4)``, each step one
        annotation interval long (``WorldConfig.speeds``); ``None``: one speed.

    Returns
    -------
    EwapImport
    """
    seq = Path(sequence)
    for name in ("obsmat.txt", *(("map.xml",) if walls else ()), "destinations.txt"):
        if not (seq / name).is_file():
            raise InputError(f"{seq}: no {name} (an EWAP sequence folder has obsmat.txt, "
                             "map.xml, destinations.txt and optionally groups.txt; map.xml "
                             "is not needed without the walls)")  # fmt: skip
    obs = read_obsmat(seq / "obsmat.txt")
    segments = _walls(seq / "map.xml") if walls else np.zeros((0, 2, 2))
    dest = np.array([v for _, v in _numbers(seq / "destinations.txt", 2)]).reshape(-1, 2)
    groups = _groups(seq / "groups.txt", set(obs["subject"]))
    # one model step per annotation interval: the median distance walked per interval
    by = obs.groupby("subject", sort=False)
    walked = by[["x", "y"]].diff().dropna()
    step = float(np.round(np.median(np.hypot(walked["x"], walked["y"])), 2))
    if not step > 0:
        raise InputError(f"{seq / 'obsmat.txt'}: the pedestrians do not move")
    interval = float(np.round(np.median(by["t"].diff().dropna()), 6))
    try:
        world = crowd_world(step, walls, speeds, interval if speeds else None)
    except InputError as e:
        raise InputError(f"speeds: {e}") from None
    rows = []
    for subject, g in by:
        xy = g[["x", "y"]].to_numpy()
        path = float(np.hypot(*np.diff(xy, axis=0).T).sum())
        d = np.hypot(*(dest - xy[-1]).T) if len(dest) else np.zeros(0)
        use = len(d) and d.min() <= near
        goal = dest[int(np.argmin(d))] if use else xy[-1]
        reason = (
            f"fewer than {min_samples} samples" if len(g) < min_samples
            else "walked less than 3 model steps" if path < 3 * step else ""
        )  # fmt: skip
        rows.append(
            {
                "subject": subject,
                "samples": len(g),
                "seconds": float(g["t"].iloc[-1] - g["t"].iloc[0]),
                "group": groups.get(subject, ""),
                "destination_x": float(goal[0]),
                "destination_y": float(goal[1]),
                "destination": "destinations.txt" if use else "last sample",
                "kept": not reason,
                "reason": reason,
            }
        )
    peds = pd.DataFrame(rows)  # (in the order of the ids, as read_obsmat gives them)
    kept = peds[peds["kept"]]
    if kept.empty:
        raise InputError(f"{seq}: no pedestrian has {min_samples} samples or more")
    traj = obs[obs["subject"].isin(kept["subject"])]
    traj = traj.assign(trial=TRIAL)[["subject", "trial", "t", "x", "y"]]
    layout = _layout(segments, kept, obs, groups)
    with staged_folder(out) as tmp:
        traj.to_csv(tmp / "trajectories.csv", index=False)
        layout.to_csv(tmp / "layout.csv", index=False)
        write_text(tmp / "world.toml", _world_text(world, seq, walls))
        peds.to_csv(tmp / "pedestrians.csv", index=False)
    return EwapImport(Path(out), peds, world)


def _layout(
    walls: np.ndarray, kept: pd.DataFrame, obs: pd.DataFrame, groups: dict[str, str]
) -> pd.DataFrame:
    """``layout.csv``: the walls and the tracks for every subject, each goal for its own."""
    cols = ["subject", "trial", "kind", "x", "y", "x2", "y2", "t", "id", "group"]
    wall = pd.DataFrame(
        {
            "subject": "", "trial": TRIAL, "kind": "wall",
            "x": walls[:, 0, 0], "y": walls[:, 0, 1], "x2": walls[:, 1, 0], "y2": walls[:, 1, 1],
        }
    )  # fmt: skip
    goal = pd.DataFrame(
        {
            "subject": kept["subject"], "trial": TRIAL, "kind": "goal",
            "x": kept["destination_x"], "y": kept["destination_y"],
        }
    )  # fmt: skip
    tracks = pd.DataFrame(
        {
            "subject": "", "trial": TRIAL, "kind": "pedestrian", "x": obs["x"], "y": obs["y"],
            "t": obs["t"], "id": obs["subject"],
            "group": [groups.get(s, "") for s in obs["subject"]],
        }
    )  # fmt: skip
    return pd.concat([wall, goal, tracks], ignore_index=True).reindex(columns=cols)


def _world_text(world: WorldConfig, seq: Path, walls: bool) -> str:
    head = (
        f"# The crowd world of the EWAP sequence {seq.name}, written by `bayes-modirl import "
        "ewap`:\n# a walker's own destination (goal), "
        + ("the walls (wall) and " if walls else "")
        + "the other pedestrians where they are\n# at each decision (pedestrian; its "
        "companions left out); one model step per annotation interval.\n"
    )
    return head + world_toml(world)
