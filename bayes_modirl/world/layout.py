"""Layouts: the walkway and the targets and obstacles of one trial."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import Walkway


@dataclass(frozen=True)
class Layout:
    """Objects of one trial.

    Attributes
    ----------
    walkway
        The walkway (centre polyline and width).
    targets
        Target centres, shape (K_t, 2).
    obstacles
        Obstacle centres, shape (K_o, 2).
    """

    walkway: Walkway
    targets: np.ndarray
    obstacles: np.ndarray

    def __post_init__(self) -> None:
        for name in ("targets", "obstacles"):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(-1, 2)
            object.__setattr__(self, name, arr)


def sample_layout(
    cfg: WorldConfig,
    rng: np.random.Generator,
    *,
    walkway: Walkway | None = None,
    n_targets: int | None = None,
    n_obstacles: int | None = None,
) -> Layout:
    """Sample a layout: objects uniform along the walkway within ``±cfg.object_spread``.

    Objects are placed at arc length uniform in ``[2 m, length − 5 m]`` of the centre line
    and at a uniform lateral offset, so the walker never starts in contact.

    Parameters
    ----------
    cfg
        World configuration (numbers of objects, spread, walkway geometry).
    rng
        Random generator.
    walkway
        A walkway to use instead of the default straight one (a polyline works).
    n_targets, n_obstacles
        Override the configuration's numbers of objects.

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

    nt = cfg.n_targets if n_targets is None else n_targets
    no = cfg.n_obstacles if n_obstacles is None else n_obstacles
    return Layout(walkway, place(nt), place(no))
