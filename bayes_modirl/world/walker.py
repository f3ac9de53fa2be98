"""The simulated walker: observes the modules' states and acts by softmax (paper Eqs. 8–9, 13).

At every step the walker sees, per module, the nearest object of its kind (targets vanish once
touched; with no object left, the module sees distance ∞, i.e. the farthest bin at bearing 0)
and the walkway; it draws an action from ``softmax(η Σₙ wₙ Q₁⁽ⁿ⁾(sₜ⁽ⁿ⁾, ·))``, turns, steps.
Many episodes are simulated at once (arrays carry a leading episode axis ``B``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import encode_object, encode_walkway
from bayes_modirl.world.geometry import Walkway, advance, relative_polar
from bayes_modirl.world.layout import Layout
from bayes_modirl.world.qtables import QTables


def nearest_object(
    xy: np.ndarray, heading: np.ndarray, objects: np.ndarray, alive: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance and bearing of the nearest live object.

    Parameters
    ----------
    xy
        Walker positions, shape (B, 2).
    heading
        Headings, shape (B,).
    objects
        Object centres, shape (B, K, 2) (padded).
    alive
        Which objects exist, shape (B, K) bool.

    Returns
    -------
    distance : numpy.ndarray
        Shape (B,); ``inf`` where no object is alive.
    bearing : numpy.ndarray
        Shape (B,); 0 where no object is alive.
    """
    if objects.shape[1] == 0:
        return np.full(len(xy), np.inf), np.zeros(len(xy))
    d, b = relative_polar(xy[:, None, :], heading[:, None], objects)
    d = np.where(alive, d, np.inf)
    k = np.argmin(d, axis=1)
    rows = np.arange(len(xy))
    dist, bear = d[rows, k], b[rows, k]
    return dist, np.where(np.isfinite(dist), bear, 0.0)


def walkway_state(
    xy: np.ndarray, heading: np.ndarray, walkways: list[Walkway], walkway_index: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ρ and walkway direction ψ (relative to heading) of each walker.

    Parameters
    ----------
    xy
        Shape (B, 2).
    heading
        Shape (B,).
    walkways
        Distinct walkways.
    walkway_index
        Which walkway each episode walks on, shape (B,) int.

    Returns
    -------
    rho, psi : numpy.ndarray
        Each of shape (B,).
    """
    rho = np.empty(len(xy))
    psi = np.empty(len(xy))
    for i, w in enumerate(walkways):
        sel = walkway_index == i
        r, direction = w.locate(xy[sel])
        rho[sel] = r
        psi[sel] = direction - heading[sel]
    return rho, psi


def observe(
    xy: np.ndarray,
    heading: np.ndarray,
    targets: np.ndarray,
    target_alive: np.ndarray,
    obstacles: np.ndarray,
    walkways: list[Walkway],
    walkway_index: np.ndarray,
    cfg: WorldConfig,
) -> np.ndarray:
    """Every module's state index for a batch of walkers.

    Parameters
    ----------
    xy, heading
        Poses, shapes (B, 2) and (B,).
    targets, target_alive
        Padded targets (B, K_t, 2) and which remain (B, K_t).
    obstacles
        Padded obstacles (B, K_o, 2); padding rows must be ``nan``.
    walkways, walkway_index
        Distinct walkways and each episode's index into them, shape (B,).
    cfg
        World configuration.

    Returns
    -------
    numpy.ndarray
        Shape (B, N) int: states of (target, obstacle, walkway).
    """
    dt, bt = nearest_object(xy, heading, targets, target_alive)
    do, bo = nearest_object(xy, heading, obstacles, ~np.isnan(obstacles[..., 0]))
    rho, psi = walkway_state(xy, heading, walkways, walkway_index)
    return np.stack(
        [encode_object(dt, bt, cfg), encode_object(do, bo, cfg), encode_walkway(rho, psi, cfg)],
        axis=1,
    )


@dataclass(frozen=True)
class Episodes:
    """Simulated episodes (one per trial).

    Attributes
    ----------
    xy
        Positions, shape (B, T+1, 2); ``xy[:, t]`` is where step ``t`` starts.
    heading
        Headings, shape (B, T+1).
    actions
        Actions taken, shape (B, T).
    states
        Module states observed before each action, shape (B, T, N).
    touched_at
        Step after which each target was touched, shape (B, K_t); −1 if never (and for padding).
    obstacle_contacts
        Steps that ended within contact radius of an obstacle, shape (B,).
    on_walkway
        Whether each position ``xy[:, 1:]`` lies on the walkway, shape (B, T).
    """

    xy: np.ndarray
    heading: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    touched_at: np.ndarray
    obstacle_contacts: np.ndarray
    on_walkway: np.ndarray

    @property
    def targets_touched(self) -> np.ndarray:
        """Targets touched per episode, shape (B,)."""
        return (self.touched_at >= 0).sum(axis=1)


def _pad(arrays: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    k = max((len(a) for a in arrays), default=0)
    out = np.full((len(arrays), k, 2), np.nan)
    mask = np.zeros((len(arrays), k), bool)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
        mask[i, : len(a)] = True
    return out, mask


def simulate(
    layouts: list[Layout],
    weights: np.ndarray,
    eta: np.ndarray | float,
    qtables: QTables,
    n_steps: int,
    rng: np.random.Generator,
    *,
    start_xy: np.ndarray | None = None,
    start_heading: np.ndarray | None = None,
) -> Episodes:
    """Walk ``n_steps`` in each layout with softmax action selection.

    Parameters
    ----------
    layouts
        One layout per episode (length B).
    weights
        Module weights on the simplex, shape (N,) or (B, N).
    eta
        Inverse temperature, scalar or shape (B,).
    qtables
        Unit Q-tables, values of shape (N, S, A).
    n_steps
        Steps per episode (T).
    rng
        Random generator (the only source of randomness).
    start_xy, start_heading
        Starting poses (B, 2) and (B,). By default the walker starts at the first centre-line
        point, laterally within a quarter of the walkway width, heading along the walkway
        within ±10°.

    Returns
    -------
    Episodes
    """
    cfg = qtables.config
    B = len(layouts)
    q = qtables.values  # (N, S, A)
    w = np.broadcast_to(np.asarray(weights, float), (B, q.shape[0]))
    eta_b = np.broadcast_to(np.asarray(eta, float), (B,))
    walkways: list[Walkway] = []
    walkway_index = np.empty(B, int)
    for i, lay in enumerate(layouts):
        for j, ww in enumerate(walkways):
            if ww is lay.walkway or (
                ww.width == lay.walkway.width
                and ww.points.shape == lay.walkway.points.shape
                and np.array_equal(ww.points, lay.walkway.points)
            ):
                walkway_index[i] = j
                break
        else:
            walkway_index[i] = len(walkways)
            walkways.append(lay.walkway)
    targets, alive = _pad([lay.targets for lay in layouts])
    obstacles, _ = _pad([lay.obstacles for lay in layouts])

    if start_xy is None or start_heading is None:
        p0 = np.stack([lay.walkway.points[0] for lay in layouts])
        seg = np.stack([lay.walkway.points[1] - lay.walkway.points[0] for lay in layouts])
        direction = np.arctan2(seg[:, 1], seg[:, 0])
        normal = np.stack([-np.sin(direction), np.cos(direction)], axis=1)
        widths = np.array([lay.walkway.width for lay in layouts])
        lateral = rng.uniform(-0.25, 0.25, size=B) * widths
        xy0 = p0 + normal * lateral[:, None]
        h0 = direction + np.deg2rad(rng.uniform(-10, 10, size=B))
    xy_now = np.asarray(start_xy, float) if start_xy is not None else xy0
    h_now = np.asarray(start_heading, float) if start_heading is not None else h0

    T, N = n_steps, q.shape[0]
    xy = np.empty((B, T + 1, 2))
    heading = np.empty((B, T + 1))
    actions = np.empty((B, T), np.int64)
    states = np.empty((B, T, N), np.int64)
    touched_at = np.full(alive.shape, -1)
    contacts = np.zeros(B, np.int64)
    on_walk = np.empty((B, T), bool)
    xy[:, 0], heading[:, 0] = xy_now, h_now
    turns = cfg.turns_rad
    for t in range(T):
        s = observe(xy_now, h_now, targets, alive, obstacles, walkways, walkway_index, cfg)
        logits = eta_b[:, None] * np.einsum("bn,bna->ba", w, q[np.arange(N), s])
        a = np.argmax(logits + rng.gumbel(size=logits.shape), axis=1)
        xy_now, h_now = advance(xy_now, h_now, turns[a], cfg.step_length)
        if targets.shape[1]:
            d_t = np.hypot(*(targets - xy_now[:, None, :]).transpose(2, 0, 1))
            hit = alive & (d_t < cfg.contact_radius)
            touched_at[hit] = t
            alive &= ~hit
        if obstacles.shape[1]:
            d_o = np.hypot(*(obstacles - xy_now[:, None, :]).transpose(2, 0, 1))
            contacts += np.any(d_o < cfg.contact_radius, axis=1)
        rho, _ = walkway_state(xy_now, h_now, walkways, walkway_index)
        on_walk[:, t] = np.abs(rho) <= np.array([walkways[i].width for i in walkway_index]) / 2
        states[:, t], actions[:, t] = s, a
        xy[:, t + 1], heading[:, t + 1] = xy_now, h_now
    return Episodes(xy, heading, actions, states, touched_at, contacts, on_walk)
