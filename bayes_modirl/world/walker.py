"""The simulated walker: observes the modules' states and acts by softmax (paper Eqs. 8–9, 13).

At every step each module of the configuration observes its state in the scene
(:meth:`~bayes_modirl.world.modules.Module.observe`: in the default world the nearest target,
the nearest obstacle and the walkway); objects of a kind that a collecting module looks at
vanish once touched. The walker draws an action from
``softmax(η Σₙ wₙ Q₁⁽ⁿ⁾(sₜ⁽ⁿ⁾, ·) + b)`` (``b`` an optional per-action bias, zero by default),
turns, steps. Many episodes are simulated at once (arrays carry a leading episode axis ``B``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bayes_modirl.errors import InputError
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import Walkway, advance
from bayes_modirl.world.layout import Layout, scene_objects
from bayes_modirl.world.modules import Scene, nearest_object
from bayes_modirl.world.qtables import QTables

__all__ = ["Episodes", "nearest_object", "observe", "simulate"]


def observe(scene: Scene, cfg: WorldConfig) -> np.ndarray:
    """Every module's state index for a batch of walkers.

    Parameters
    ----------
    scene
        The walkers' poses (B of them), the layout objects per kind and the walkways.
    cfg
        World configuration; its modules are observed in order.

    Returns
    -------
    numpy.ndarray
        Shape (B, N) int: the state of each module.
    """
    return np.stack([m.observe(scene, cfg) for m in cfg.modules], axis=1)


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
        Per consumed layout kind (e.g. ``"target"``): the step after which each object was
        touched, shape (B, K); −1 if never (and for padding).
    contacts
        Per layout kind: steps that ended within contact radius of an object of that kind,
        shape (B,).
    on_walkway
        Whether each position ``xy[:, 1:]`` lies on the walkway, shape (B, T) (all False
        for layouts without a walkway).
    """

    xy: np.ndarray
    heading: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    touched_at: dict[str, np.ndarray]
    contacts: dict[str, np.ndarray]
    on_walkway: np.ndarray

    def touched(self, kind: str) -> np.ndarray:
        """Objects of a consumed kind touched per episode, shape (B,) (0 for other kinds)."""
        if kind not in self.touched_at:
            return np.zeros(len(self.xy), np.int64)
        return (self.touched_at[kind] >= 0).sum(axis=1)

    @property
    def targets_touched(self) -> np.ndarray:
        """The default world's targets touched per episode, shape (B,)."""
        return self.touched("target")

    @property
    def obstacle_contacts(self) -> np.ndarray:
        """The default world's steps ending in contact with an obstacle, shape (B,)."""
        return self.contacts.get("obstacle", np.zeros(len(self.xy), np.int64))


def _pad(arrays: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    k = max((len(a) for a in arrays), default=0)
    out = np.full((len(arrays), k, 2), np.nan)
    mask = np.zeros((len(arrays), k), bool)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
        mask[i, : len(a)] = True
    return out, mask


def _points_only(layout: Layout, kind: str) -> bool:
    return not len(layout.segments.get(kind, ())) and not len(layout.tracks.get(kind, ()))


def _check_dynamic(
    dynamic: list[str],
    cfg: WorldConfig,
    layouts: list[Layout],
    start_time: np.ndarray | None,
    step_seconds: float | None,
) -> None:
    """Walls and moving objects are not collected; moving ones need the walkers' clocks."""
    collected = [k for k in dynamic if k in cfg.consumed_kinds]
    if collected:
        raise InputError(
            f"simulating: a collect module looks at {collected[0]!r}, whose objects include "
            "walls or moving objects; only points that do not move can be collected"
        )
    if any(lay.moves for lay in layouts) and (start_time is None or not step_seconds):
        raise InputError(
            "simulating among moving objects needs each walker's start_time and the "
            "step_seconds of one step"
        )


def _seen(
    layouts: list[Layout],
    kind: str,
    xy: np.ndarray,
    now: np.ndarray | None,
    names: list[str | None],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Objects of one kind as each walker sees them now, padded: positions (B, K, 2),
    alive (B, K), companions (B, K)."""
    per = [
        scene_objects(lay, [kind], xy[b : b + 1], None if now is None else now[b : b + 1], names[b])
        for b, lay in enumerate(layouts)
    ]
    K = max(p[0][kind].shape[1] for p in per)
    pos = np.full((len(layouts), K, 2), np.nan)
    alive = np.zeros((len(layouts), K), bool)
    comp = np.zeros((len(layouts), K), bool)
    for b, (o, a, c) in enumerate(per):
        k = o[kind].shape[1]
        pos[b, :k], alive[b, :k], comp[b, :k] = o[kind][0], a[kind][0], c[kind][0]
    return pos, alive, comp


def _distinct_walkways(layouts: list[Layout]) -> tuple[list[Walkway], np.ndarray]:
    """The layouts' distinct walkways and the index of each layout's (0 without one)."""
    walkways: list[Walkway] = []
    walkway_index = np.zeros(len(layouts), int)
    for i, lay in enumerate(layouts):
        if lay.walkway is None:
            continue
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
    return walkways, walkway_index


def _default_starts(
    layouts: list[Layout], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Start poses (B, 2) and (B,) at each walkway's first centre-line point, laterally
    within a quarter of its width, heading along it within ±10°."""
    if any(lay.walkway is None for lay in layouts):
        raise ValueError("layouts without a walkway need start_xy and start_heading")
    B = len(layouts)
    p0 = np.stack([lay.walkway.points[0] for lay in layouts])
    seg = np.stack([lay.walkway.points[1] - lay.walkway.points[0] for lay in layouts])
    direction = np.arctan2(seg[:, 1], seg[:, 0])
    normal = np.stack([-np.sin(direction), np.cos(direction)], axis=1)
    widths = np.array([lay.walkway.width for lay in layouts])
    lateral = rng.uniform(-0.25, 0.25, size=B) * widths
    return p0 + normal * lateral[:, None], direction + np.deg2rad(rng.uniform(-10, 10, size=B))


def _action_bias(action_bias: np.ndarray | None, B: int, A: int) -> np.ndarray:
    """The walkers' action bias, shape (A,) or (B, A); zeros (A,) when there is none."""
    bias = np.zeros(A) if action_bias is None else np.asarray(action_bias, float)
    if bias.shape not in ((A,), (B, A)):
        raise ValueError(f"action_bias must have shape ({A},) or ({B}, {A}), got {bias.shape}")
    return bias


def _step_seconds(cfg: WorldConfig, step_seconds: float | None) -> float | None:
    """A step's duration: the world's own where it has speeds (a different one given is a
    ``ValueError``), else ``step_seconds``."""
    if not cfg.speeds:
        return step_seconds
    if step_seconds is not None and not np.isclose(step_seconds, cfg.step_seconds):
        raise ValueError(
            f"step_seconds = {step_seconds:g}, but the world's steps with speeds last "
            f"{cfg.step_seconds:g} s"
        )
    return cfg.step_seconds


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
    action_bias: np.ndarray | None = None,
    start_time: np.ndarray | None = None,
    step_seconds: float | None = None,
    subjects: Sequence[str] | None = None,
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
    action_bias
        Intrinsic preference of each action, added to the logits, shape (A,) or one per
        walker (B, A) (default none): the walker picks actions by
        ``softmax(η Σₙ wₙ Q₁⁽ⁿ⁾ + b)``.
    start_time, step_seconds
        Each walker's time at its start (s), shape (B,), and the duration of one step:
        needed when an object of the layouts moves (a recorded crowd, replayed: step ``t``
        of walker ``b`` sees the others where they are at ``start_time[b] + t ·
        step_seconds``). A world with speeds has its own ``step_seconds``, the default.
    subjects
        Each walker's name, length B: its own track among the moving objects is not seen,
        and its group (``Layout.groups``) decides its companions.

    Returns
    -------
    Episodes
    """
    cfg = qtables.config
    if cfg is None:
        raise ValueError("simulating needs Q-tables computed for a world configuration")
    step_seconds = _step_seconds(cfg, step_seconds)
    B = len(layouts)
    q = qtables.values  # (N, S, A)
    w = np.broadcast_to(np.asarray(weights, float), (B, q.shape[0]))
    eta_b = np.broadcast_to(np.asarray(eta, float), (B,))
    bias = _action_bias(action_bias, B, q.shape[2])
    walkways, walkway_index = _distinct_walkways(layouts)
    kinds = list(dict.fromkeys([*cfg.object_kinds, *(k for lay in layouts for k in lay.kinds)]))
    # kinds with walls or moving objects are seen anew at every step; the others are padded
    # once and vanish when collected
    dynamic = [k for k in kinds if any(not _points_only(lay, k) for lay in layouts)]
    _check_dynamic(dynamic, cfg, layouts, start_time, step_seconds)
    names = [None] * B if subjects is None else [str(s) for s in subjects]
    objects, alive, companion = {}, {}, {}
    for kind in kinds:
        if kind not in dynamic:
            objects[kind], alive[kind] = _pad([lay.of(kind) for lay in layouts])
    consumed = [k for k in cfg.consumed_kinds if k in objects]

    if start_xy is None or start_heading is None:
        xy0, h0 = _default_starts(layouts, rng)
    xy_now = np.asarray(start_xy, float) if start_xy is not None else xy0
    h_now = np.asarray(start_heading, float) if start_heading is not None else h0

    T, N = n_steps, q.shape[0]
    xy = np.empty((B, T + 1, 2))
    heading = np.empty((B, T + 1))
    actions = np.empty((B, T), np.int64)
    states = np.empty((B, T, N), np.int64)
    touched_at = {k: np.full(alive[k].shape, -1) for k in consumed}
    contacts = {k: np.zeros(B, np.int64) for k in kinds}
    on_walk = np.zeros((B, T), bool)
    has_walkway = np.array([lay.walkway is not None for lay in layouts])
    widths = np.array([lay.walkway.width if lay.walkway is not None else 0.0 for lay in layouts])
    xy[:, 0], heading[:, 0] = xy_now, h_now
    turns, steps = cfg.action_turns_rad, cfg.action_steps
    t0 = None if start_time is None else np.asarray(start_time, float)
    for t in range(T):
        now = None if t0 is None else t0 + t * step_seconds
        for kind in dynamic:
            objects[kind], alive[kind], companion[kind] = _seen(layouts, kind, xy_now, now, names)
        scene = Scene(xy_now, h_now, objects, alive, tuple(walkways), walkway_index, companion)
        s = observe(scene, cfg)
        logits = eta_b[:, None] * np.einsum("bn,bna->ba", w, q[np.arange(N), s]) + bias
        a = np.argmax(logits + rng.gumbel(size=logits.shape), axis=1)
        xy_now, h_now = advance(xy_now, h_now, turns[a], steps[a])
        for kind in kinds:
            if not objects[kind].shape[1]:
                continue
            d = np.hypot(*(objects[kind] - xy_now[:, None, :]).transpose(2, 0, 1))
            near = d < cfg.reach(kind)
            if kind in dynamic:
                near &= alive[kind]  # (not a walker's own recorded track, nor padding)
            if kind in touched_at:
                hit = alive[kind] & near
                touched_at[kind][hit] = t
                alive[kind] &= ~hit
            contacts[kind] += np.any(near, axis=1)
        if walkways:
            rho, _ = Scene(xy_now, h_now, {}, {}, tuple(walkways), walkway_index).walkway_frame()
            on_walk[:, t] = has_walkway & (np.abs(rho) <= widths / 2)
        states[:, t], actions[:, t] = s, a
        xy[:, t + 1], heading[:, t + 1] = xy_now, h_now
    return Episodes(xy, heading, actions, states, touched_at, contacts, on_walk)
