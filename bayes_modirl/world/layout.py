"""Layouts: the walkway and the objects of one trial, and the simulator's layout sampler.

An object of a layout kind is one of three forms, and a kind may mix them:

* a **point** that does not move (a target, an obstacle; ``objects``);
* a **line segment** (a wall; ``segments``): a module sees the segment's nearest point, so a
  corridor or a doorway is one object, not hundreds of points;
* a **moving object** (another pedestrian; ``tracks``): its recorded positions over time; a
  module sees where it is at the moment of each decision, interpolated linearly between its
  samples, and only while it is recorded.

:func:`scene_objects` turns any of them into what a :class:`~bayes_modirl.world.modules.Scene`
holds: per kind, one position per walker and object, and which of them exist.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from bayes_modirl.errors import InputError
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import Walkway

#: Seconds by which a moment may lie outside a moving object's first and last sample and
#: still see it there (times written to text files round to microseconds).
TIME_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Tracks:
    """Moving objects of one layout kind: each object's recorded positions over time.

    Attributes
    ----------
    ids
        The objects' names, length K.
    t
        Sample times (s) of each object, shape (K, M), increasing along each row and
        ``nan``-padded past an object's last sample.
    xy
        Positions (m) at those times, shape (K, M, 2), padded alike.
    """

    ids: tuple[str, ...]
    t: np.ndarray
    xy: np.ndarray

    @classmethod
    def from_samples(
        cls, ids: Sequence[str], t: np.ndarray, xy: np.ndarray, where: str = "layout"
    ) -> Tracks:
        """Tracks from one row per sample.

        Parameters
        ----------
        ids
            The object each sample belongs to, length R.
        t
            Sample times (s), shape (R,); each object's times must differ.
        xy
            Positions, shape (R, 2).
        where
            Name used in messages.
        """
        ids = np.asarray([str(i) for i in ids])
        t = np.asarray(t, float)
        xy = np.asarray(xy, float).reshape(-1, 2)
        names, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
        rank = np.empty(len(names), int)
        rank[np.argsort(first, kind="stable")] = np.arange(len(names))  # in order first named
        obj = rank[inverse]
        order = np.lexsort((t, obj))
        obj, t, xy = obj[order], t[order], xy[order]
        counts = np.bincount(obj, minlength=len(names))
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        col = np.arange(len(obj)) - start[obj]
        repeated = (np.diff(obj) == 0) & (np.diff(t) <= 0)
        if repeated.any():
            name = str(names[np.argsort(first, kind="stable")][obj[1:][repeated][0]])
            raise InputError(f"{where}: moving object {name!r} has two samples at one time")
        M = int(counts.max(initial=0))
        T = np.full((len(names), M), np.nan)
        P = np.full((len(names), M, 2), np.nan)
        T[obj, col] = t
        P[obj, col] = xy
        return cls(tuple(names[np.argsort(first, kind="stable")].tolist()), T, P)

    def __len__(self) -> int:
        return len(self.ids)

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where every object is at given moments.

        Parameters
        ----------
        times
            Moments (s), shape (B,).

        Returns
        -------
        positions : numpy.ndarray
            Shape (B, K, 2), linear between an object's samples (``nan`` where it is not
            recorded).
        present : numpy.ndarray
            Shape (B, K) bool: the moment lies within the object's first and last sample
            (to :data:`TIME_TOLERANCE`).
        """
        times = np.asarray(times, float)
        B, K = len(times), len(self.ids)
        pos = np.full((B, K, 2), np.nan)
        first = self.t[:, 0] if K else np.zeros(0)
        last = np.nanmax(self.t, axis=1) if K else np.zeros(0)
        # (within a microsecond: recorded times in text and a walker's clock agree to that)
        present = (times[:, None] >= first[None] - TIME_TOLERANCE) & (
            times[:, None] <= last[None] + TIME_TOLERANCE
        )
        for k in np.flatnonzero(present.any(axis=0)):
            ok = np.isfinite(self.t[k])
            sel = present[:, k]
            for c in (0, 1):
                pos[sel, k, c] = np.interp(times[sel], self.t[k, ok], self.xy[k, ok, c])
        return pos, present


@dataclass(frozen=True)
class Layout:
    """Objects of one trial.

    Attributes
    ----------
    walkway
        The walkway (centre polyline and width); ``None`` for a layout without one (allowed
        when no module needs it).
    objects
        Centres of the objects that do not move, per layout kind (``"target"``,
        ``"obstacle"``, or any kind a world's modules look at), each of shape (K, 2).
    segments
        Line segments per kind (walls), each of shape (K, 2, 2): the two ends.
    tracks
        Moving objects per kind (:class:`Tracks`).
    groups
        Who walks with whom: object name → group name (a moving object and a walker of the
        same group are companions; a walker's name is its subject's).
    """

    walkway: Walkway | None
    objects: Mapping[str, np.ndarray] = field(default_factory=dict)
    segments: Mapping[str, np.ndarray] = field(default_factory=dict)
    tracks: Mapping[str, Tracks] = field(default_factory=dict)
    groups: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        objects = {
            str(k): np.asarray(v, dtype=float).reshape(-1, 2) for k, v in self.objects.items()
        }
        object.__setattr__(self, "objects", objects)
        segments = {
            str(k): np.asarray(v, dtype=float).reshape(-1, 2, 2) for k, v in self.segments.items()
        }
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "tracks", {str(k): v for k, v in self.tracks.items()})
        object.__setattr__(self, "groups", {str(k): str(v) for k, v in self.groups.items()})

    def of(self, kind: str) -> np.ndarray:
        """Centres of the objects of one kind that do not move, shape (K, 2) (K = 0 if
        there are none)."""
        return self.objects.get(kind, np.zeros((0, 2)))

    @property
    def kinds(self) -> tuple[str, ...]:
        """Every kind with an object of any form, in the order first named."""
        return tuple(dict.fromkeys([*self.objects, *self.segments, *self.tracks]))

    @property
    def only_points(self) -> bool:
        """Whether every object is a point that does not move (no walls, nothing moving)."""
        return not any(len(v) for v in self.segments.values()) and not any(
            len(v) for v in self.tracks.values()
        )

    @property
    def moves(self) -> bool:
        """Whether some object moves (then every decision needs its time)."""
        return any(len(v) for v in self.tracks.values())

    @property
    def targets(self) -> np.ndarray:
        """The default world's targets, shape (K_t, 2): :meth:`of` ``("target")``."""
        return self.of("target")

    @property
    def obstacles(self) -> np.ndarray:
        """The default world's obstacles, shape (K_o, 2): :meth:`of` ``("obstacle")``."""
        return self.of("obstacle")


def nearest_on_segments(xy: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """The nearest point of every segment to every position.

    Parameters
    ----------
    xy
        Positions, shape (B, 2).
    segments
        Segments, shape (K, 2, 2) (the same for every position) or (B, K, 2, 2).

    Returns
    -------
    numpy.ndarray
        Shape (B, K, 2): the foot of the perpendicular, or the nearer end.
    """
    xy = np.asarray(xy, float)
    seg = np.asarray(segments, float)
    a = seg[..., 0, :]
    v = seg[..., 1, :] - a
    length2 = np.sum(v * v, axis=-1)
    rel = xy[:, None, :] - a
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(length2 > 0, np.sum(rel * v, axis=-1) / length2, 0.0)
    u = np.clip(u, 0.0, 1.0)
    return a + u[..., None] * v


def scene_objects(
    layout: Layout,
    kinds: Sequence[str],
    xy: np.ndarray,
    times: np.ndarray | None = None,
    subject: str | None = None,
    where: str = "layout",
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """What B decisions see of a layout: per kind, where each object is and whether it exists.

    Points that do not move come first, then the segments' nearest points, then the moving
    objects where they are at each decision's time; a walker's own track (the object named
    like ``subject``) is not among them.

    Parameters
    ----------
    layout
        The trial's layout.
    kinds
        The kinds to resolve.
    xy
        The walkers' positions, shape (B, 2).
    times
        Each decision's time (s), shape (B,); needed when an object moves.
    subject
        The walker's name (its own track is left out; its group decides companions).
    where
        Name used in messages.

    Returns
    -------
    objects : dict
        Per kind, shape (B, K, 2).
    alive : dict
        Per kind, shape (B, K) bool.
    companion : dict
        Per kind, shape (B, K) bool: the object walks in the walker's group.
    """
    xy = np.asarray(xy, float)
    B = len(xy)
    mine = layout.groups.get(subject) if subject is not None else None
    objects, alive, companion = {}, {}, {}
    for kind in kinds:
        pts = layout.of(kind)
        seg = layout.segments.get(kind)
        tr = layout.tracks.get(kind)
        parts = [np.broadcast_to(pts, (B, *pts.shape))]
        exist = [np.ones((B, len(pts)), bool)]
        comp = [np.zeros((B, len(pts)), bool)]
        if seg is not None and len(seg):
            parts.append(nearest_on_segments(xy, seg))
            exist.append(np.ones((B, len(seg)), bool))
            comp.append(np.zeros((B, len(seg)), bool))
        if tr is not None and len(tr):
            if times is None:
                raise InputError(
                    f"{where}: objects of kind {kind!r} move (their rows have times), so the "
                    "walker's samples need times too (a 't' column)"
                )
            pos, present = tr.at(times)
            ids = np.asarray(tr.ids)
            present &= (ids != subject)[None]
            parts.append(pos)
            exist.append(present)
            groups = np.array([layout.groups.get(i) == mine and mine is not None for i in ids])
            comp.append(np.broadcast_to(groups, (B, len(ids))))
        if len(parts) == 1:
            objects[kind], alive[kind], companion[kind] = parts[0], exist[0], comp[0]
        else:
            objects[kind] = np.concatenate(parts, axis=1)
            alive[kind] = np.concatenate(exist, axis=1)
            companion[kind] = np.concatenate(comp, axis=1)
    return objects, alive, companion


def sample_layout(
    cfg: WorldConfig,
    rng: np.random.Generator,
    *,
    walkway: Walkway | None = None,
    counts: Mapping[str, int] | None = None,
) -> Layout:
    """Sample a layout: objects uniform along the walkway within ``±cfg.object_spread``.

    Objects are placed at arc length uniform in ``[2 m, length − 5 m]`` of the centre line
    and at a uniform lateral offset, so the walker never starts in contact. Kinds are placed
    in the order of ``cfg.object_counts``.

    Parameters
    ----------
    cfg
        World configuration (numbers of objects, spread, walkway geometry).
    rng
        Random generator.
    walkway
        A walkway to use instead of the default straight one (a polyline works).
    counts
        Objects per kind, overriding the configuration's (kinds it does not name keep
        theirs).

    Returns
    -------
    Layout
    """
    walkway = walkway or Walkway.straight(cfg.walkway_length, cfg.walkway_width)
    pts = walkway.points
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]

    def place(k: int) -> np.ndarray:
        s = rng.uniform(min(2.0, total / 2), max(total - 5.0, total / 2 + 1e-9), size=k)
        lateral = rng.uniform(-cfg.object_spread, cfg.object_spread, size=k)
        i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        tangent = seg[i] / seg_len[i, None]
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # left of the direction
        return pts[i] + tangent * (s - cum[i])[:, None] + normal * lateral[:, None]

    n = dict(cfg.object_counts) | dict(counts or {})
    return Layout(walkway, {kind: place(int(k)) for kind, k in n.items()})
