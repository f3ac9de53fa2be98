"""Plane geometry of the walkway world: poses, the walker's step, the walkway centre line.

Conventions (used by every module of the package, and tested):

* World frame: x along the default walkway, y to its left; angles counter-clockwise from +x.
* A positive turn is to the left (counter-clockwise).
* A relative bearing ``θ = angle_to_object − heading`` is positive when the object is on the
  walker's left.
* The signed walkway distance ``ρ`` is positive on the left of the centre line, looking along
  its direction; the walkway heading state ``ψ = walkway direction − heading`` is positive when
  the walkway runs to the walker's left (the walker would turn left to align with it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles (radians) into [-π, π).

    Parameters
    ----------
    a
        Angles of any shape.

    Returns
    -------
    numpy.ndarray
        Same shape, wrapped.
    """
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def advance(
    xy: np.ndarray, heading: np.ndarray, turn: np.ndarray, step_length: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the walker: turn by ``turn``, then walk ``step_length`` forward.

    Parameters
    ----------
    xy
        Positions, shape (..., 2).
    heading
        Headings in radians, shape (...).
    turn
        Heading changes in radians (positive = left), shape broadcastable to (...).
    step_length
        Metres per step: one value, or one per step, shape broadcastable to (...).

    Returns
    -------
    xy_next : numpy.ndarray
        Shape (..., 2).
    heading_next : numpy.ndarray
        Shape (...), wrapped into [-π, π).
    """
    h = wrap_angle(np.asarray(heading) + np.asarray(turn))
    d = np.stack([np.cos(h), np.sin(h)], axis=-1) * np.asarray(step_length)[..., None]
    return np.asarray(xy) + d, h


def relative_polar(
    xy: np.ndarray, heading: np.ndarray, obj_xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance and relative bearing of objects seen from poses.

    Parameters
    ----------
    xy
        Walker positions, shape (..., 2).
    heading
        Walker headings, shape (...).
    obj_xy
        Object positions, shape (..., 2) (broadcast against ``xy``).

    Returns
    -------
    distance : numpy.ndarray
        Shape (...), metres.
    bearing : numpy.ndarray
        Shape (...), radians in [-π, π), positive = object on the left.
    """
    v = np.asarray(obj_xy) - np.asarray(xy)
    dist = np.hypot(v[..., 0], v[..., 1])
    bearing = wrap_angle(np.arctan2(v[..., 1], v[..., 0]) - heading)
    return dist, bearing


@dataclass(frozen=True)
class Walkway:
    """A walkway: a centre polyline and a width.

    The first and last segments are extended as rays, so the walkway has no ends: a walker
    past the last point is measured against the extension of the last segment.

    Parameters
    ----------
    points
        Centre line vertices in walking order, shape (K, 2), K ≥ 2.
    width
        Walkway width in metres.
    """

    points: np.ndarray
    width: float

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError("a walkway needs at least two centre-line points of shape (K, 2)")
        seg = np.diff(pts, axis=0)
        if np.any(np.hypot(seg[:, 0], seg[:, 1]) <= 0):
            raise ValueError("walkway centre-line points must be distinct in consecutive pairs")
        object.__setattr__(self, "points", pts)

    @classmethod
    def straight(cls, length: float, width: float) -> Walkway:
        """The default walkway: from (0, 0) to (length, 0)."""
        return cls(np.array([[0.0, 0.0], [float(length), 0.0]]), float(width))

    def locate(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance to the centre line and the local walkway direction.

        Parameters
        ----------
        xy
            Positions, shape (..., 2).

        Returns
        -------
        rho : numpy.ndarray
            Shape (...): signed distance to the nearest segment, positive on the left.
        direction : numpy.ndarray
            Shape (...): direction angle (radians) of that segment.
        """
        xy = np.asarray(xy, dtype=float)
        a = self.points[:-1]  # (S, 2)
        seg = self.points[1:] - a  # (S, 2)
        seg_len2 = np.sum(seg**2, axis=1)  # (S,)
        rel = xy[..., None, :] - a  # (..., S, 2)
        u = np.sum(rel * seg, axis=-1) / seg_len2  # (..., S)
        lo = np.full(len(a), 0.0)
        hi = np.full(len(a), 1.0)
        lo[0], hi[-1] = -np.inf, np.inf
        u = np.clip(u, lo, hi)
        foot = a + u[..., None] * seg
        diff = xy[..., None, :] - foot
        dist = np.hypot(diff[..., 0], diff[..., 1])  # (..., S)
        k = np.argmin(dist, axis=-1)  # (...)
        cross = (
            seg[k, 0] * np.take_along_axis(rel[..., 1], k[..., None], -1)[..., 0]
            - seg[k, 1] * np.take_along_axis(rel[..., 0], k[..., None], -1)[..., 0]
        )
        d = np.take_along_axis(dist, k[..., None], -1)[..., 0]
        rho = np.where(cross >= 0, d, -d)
        direction = np.arctan2(seg[k, 1], seg[k, 0])
        return rho, direction

    def on_walkway(self, xy: np.ndarray) -> np.ndarray:
        """Whether positions (..., 2) lie on the walkway (``|ρ| ≤ width / 2``), shape (...)."""
        rho, _ = self.locate(xy)
        return np.abs(rho) <= self.width / 2
