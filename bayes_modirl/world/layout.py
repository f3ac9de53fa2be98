"""Layouts: the walkway and the objects of one trial, and the simulator's layout sampler."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import Walkway


@dataclass(frozen=True)
class Layout:
    """Objects of one trial.

    Attributes
    ----------
    walkway
        The walkway (centre polyline and width); ``None`` for a layout without one (allowed
        when no module needs it).
    objects
        Object centres per layout kind (``"target"``, ``"obstacle"``, or any kind a world's
        modules look at), each of shape (K, 2).
    """

    walkway: Walkway | None
    objects: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        objects = {
            str(k): np.asarray(v, dtype=float).reshape(-1, 2) for k, v in self.objects.items()
        }
        object.__setattr__(self, "objects", objects)

    def of(self, kind: str) -> np.ndarray:
        """Centres of the objects of one kind, shape (K, 2) (K = 0 if there are none)."""
        return self.objects.get(kind, np.zeros((0, 2)))

    @property
    def targets(self) -> np.ndarray:
        """The default world's targets, shape (K_t, 2): :meth:`of` ``("target")``."""
        return self.of("target")

    @property
    def obstacles(self) -> np.ndarray:
        """The default world's obstacles, shape (K_o, 2): :meth:`of` ``("obstacle")``."""
        return self.of("obstacle")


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
