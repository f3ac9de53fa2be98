"""Encoding a recorded trajectory into module states and actions (array level).

The recorded path is resampled by arc length at the model's step length (in a world with
speeds in its action set, in time at its step's duration: :func:`encode_timed`); the
walking direction of each resampled segment is the heading; each step's action is the
nearest heading change of the action set (and the nearest speed); each module observes its
state in the scene (:meth:`~bayes_modirl.world.modules.Module.observe`), objects of a
collected kind vanishing once the path comes within contact radius. The walker's
simulator follows the same rules, so encoding its own trajectories reproduces its states and
actions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import wrap_angle
from bayes_modirl.world.layout import Layout, scene_objects
from bayes_modirl.world.modules import Scene
from bayes_modirl.world.walker import observe


def resample_by_arc_length(xy: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` metres of arc length along a polyline.

    Parameters
    ----------
    xy
        Recorded positions in time order, shape (K, 2); repeated points are allowed.
    step
        Arc length between output points.

    Returns
    -------
    numpy.ndarray
        Shape (M, 2), M = ⌊length / step + 0.01⌋ + 1, starting at ``xy[0]`` (the last point
        is clamped to the end of the path).
    """
    xy = np.asarray(xy, float)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    # tolerate rounding (e.g. positions written with 6 decimals): a path of k steps, each
    # within 1 % of the step length in total, keeps its last point
    m = int(np.floor(cum[-1] / step + 0.01))
    s = np.arange(m + 1) * step
    keep = np.concatenate([[True], seg > 0])
    c, p = cum[keep], xy[keep]
    return np.stack([np.interp(s, c, p[:, 0]), np.interp(s, c, p[:, 1])], axis=1)


def nearest_action(turn: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """Index of the turn nearest to ``turn`` (radians) among ``cfg.turns_deg``, same shape
    (the action itself in a world without speeds)."""
    d = np.abs(wrap_angle(np.asarray(turn)[..., None] - cfg.turns_rad))
    return np.argmin(d, axis=-1)


def timed_actions(
    xy: np.ndarray, heading: float, cfg: WorldConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The actions of a walk sampled once per model step, in a world with speeds: each
    step's speed the nearest of ``cfg.speeds`` to its distance over ``cfg.step_seconds``;
    at speed 0 the action ``stop`` (the heading kept), else the nearest turn from the
    heading before it to the step's direction, which is the heading after it (kept where
    the step does not move).

    Parameters
    ----------
    xy
        Positions at the steps' starts and the last step's end, shape (T + 1, 2).
    heading
        The heading (rad) before the first step.

    Returns
    -------
    actions : numpy.ndarray of int, shape (T,)
    heading : numpy.ndarray, shape (T + 1,)
        Before each step, and after the last.
    """
    speeds = np.asarray(cfg.speeds)
    seg = np.diff(np.asarray(xy, float), axis=0)
    speed = np.argmin(np.abs(np.hypot(*seg.T)[:, None] / cfg.step_seconds - speeds), axis=1)
    first = np.searchsorted(cfg.action_speeds, speeds)  # each speed's first action
    actions = np.empty(len(seg), np.int64)
    h = np.empty(len(seg) + 1)
    h[0] = heading
    for k, (d, v) in enumerate(zip(seg, speed, strict=True)):
        if speeds[v] == 0:
            actions[k], h[k + 1] = first[v], h[k]
            continue
        # a step that does not move (no speed 0 to take it) keeps the heading
        h[k + 1] = np.arctan2(d[1], d[0]) if np.any(d) else h[k]
        actions[k] = first[v] + nearest_action(wrap_angle(h[k + 1] - h[k]), cfg)
    return actions, h


def encode_timed(
    xy: np.ndarray,
    t: np.ndarray,
    layout: Layout,
    cfg: WorldConfig,
    *,
    initial_heading: float | None = None,
    subject: str | None = None,
) -> EncodedTrial:
    """Encode one recorded trajectory in a world with speeds: one model step every
    ``cfg.step_seconds`` from the first sample (positions interpolated in time), each
    step's action by :func:`timed_actions`.

    Parameters
    ----------
    xy, t
        Recorded positions and their times (s, strictly increasing), shapes (K, 2), (K,).
    layout, cfg, subject
        As for :func:`encode_trajectory`.
    initial_heading
        Heading (rad) at the first sample. Without it, the first step only fixes the
        heading (the direction of the first step that moves) and the encoded steps start
        at the second.

    Returns
    -------
    EncodedTrial
        T = M − 1 steps with an initial heading, M − 2 without (M times in the recording).
    """
    t = np.asarray(t, float)
    xy = np.asarray(xy, float)
    M = int(np.floor((t[-1] - t[0]) / cfg.step_seconds + 1e-6)) + 1
    times = t[0] + np.arange(M) * cfg.step_seconds
    p = np.stack([np.interp(times, t, xy[:, 0]), np.interp(times, t, xy[:, 1])], axis=1)
    if initial_heading is None:  # the first step only fixes the heading
        seg = np.diff(p, axis=0)
        moving = np.flatnonzero(np.hypot(*seg.T) > 0)
        d = seg[moving[0]] if len(moving) else np.array([1.0, 0.0])
        initial_heading = float(np.arctan2(d[1], d[0]))
        p, times = p[1:], times[1:]
    actions, heading = timed_actions(p, initial_heading, cfg)
    return encode_steps(
        p[:-1], heading[:-1], actions, p[1:], layout, cfg, times=times[:-1], subject=subject
    )


@dataclass(frozen=True)
class EncodedTrial:
    """One encoded trial.

    Attributes
    ----------
    states
        Module states before each step, shape (T, N).
    actions
        Actions, shape (T,).
    xy
        Positions where each step starts, shape (T, 2).
    heading
        Headings at those positions, shape (T,).
    """

    states: np.ndarray
    actions: np.ndarray
    xy: np.ndarray
    heading: np.ndarray


def encode_trajectory(
    xy: np.ndarray,
    layout: Layout,
    cfg: WorldConfig,
    *,
    initial_heading: float | None = None,
    t: np.ndarray | None = None,
    subject: str | None = None,
) -> EncodedTrial:
    """Encode one recorded trajectory.

    Parameters
    ----------
    xy
        Recorded positions in time order, shape (K, 2), without missing values.
    layout
        The trial's walkway and objects.
    cfg
        World configuration (step length, encoders, action set).
    initial_heading
        Heading (rad) at the first sample. Without it, the first resampled point only fixes
        the initial heading and the encoded steps start at the second.
    t
        Sample times (s), shape (K,): each resampled point's time is interpolated along the
        path's arc length (needed when an object of the layout moves).
    subject
        The walker's name (as :func:`encode_steps` takes it).

    Returns
    -------
    EncodedTrial
        T = M − 1 steps with an initial heading, M − 2 without (M resampled points).
    """
    p = resample_by_arc_length(xy, cfg.step_length)  # (M, 2)
    times = None if t is None else times_along_path(xy, np.asarray(t, float), len(p), cfg)
    seg = np.diff(p, axis=0)
    direction = np.arctan2(seg[:, 1], seg[:, 0])  # heading after each step, (M-1,)
    if initial_heading is not None:
        heading = np.concatenate([[initial_heading], direction])  # (M,)
        start = 0
    else:
        heading = np.concatenate([[np.nan], direction])
        start = 1
    turns = wrap_angle(heading[start + 1 :] - heading[start:-1])
    return encode_steps(
        p[start:-1], heading[start:-1], nearest_action(turns, cfg), p[start + 1 :], layout, cfg,
        times=None if times is None else times[start:-1], subject=subject,
    )  # fmt: skip


def times_along_path(xy: np.ndarray, t: np.ndarray, n: int, cfg: WorldConfig) -> np.ndarray:
    """The times of the first ``n`` points resampled by arc length
    (:func:`resample_by_arc_length`), interpolated along the samples' arc length.

    Parameters
    ----------
    xy, t
        Samples, shapes (K, 2) and (K,).
    n
        Resampled points (M).
    cfg
        World configuration (step length).

    Returns
    -------
    numpy.ndarray
        Shape (M,), seconds.
    """
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return np.interp(np.arange(n) * cfg.step_length, arc, t)


def first_contact(after: np.ndarray, objects: np.ndarray, radius: float) -> np.ndarray:
    """The first step whose end comes within ``radius`` of each object.

    Parameters
    ----------
    after
        Where each step ends, shape (T, 2).
    objects
        Object centres, shape (K, 2).
    radius
        Contact radius (m).

    Returns
    -------
    numpy.ndarray
        Shape (K,) int: the step index, ``T`` for an object never reached.
    """
    d = np.hypot(*(objects[None] - after[:, None]).transpose(2, 0, 1))  # (T, K)
    hit = d < radius
    return np.where(hit.any(axis=0), hit.argmax(axis=0), len(after))


def encode_steps(
    pos: np.ndarray,
    heading: np.ndarray,
    actions: np.ndarray,
    after: np.ndarray,
    layout: Layout,
    cfg: WorldConfig,
    *,
    times: np.ndarray | None = None,
    subject: str | None = None,
) -> EncodedTrial:
    """Observe the module states of given steps.

    Parameters
    ----------
    pos
        Where each step starts, shape (T, 2).
    heading
        Heading there (rad), shape (T,).
    actions
        The action of each step, shape (T,).
    after
        Where each step ends, shape (T, 2) (objects of a collected kind vanish once it is
        within contact radius).
    layout
        The trial's walkway and objects.
    cfg
        World configuration.
    times
        When each step starts (s), shape (T,): needed when an object of the layout moves.
    subject
        The walker's name: its own track among the moving objects is not seen, and its
        group decides who its companions are.

    Returns
    -------
    EncodedTrial
    """
    T = len(actions)
    companion: dict[str, np.ndarray] = {}
    if layout.only_points:
        # objects of a consumed kind vanish after the step that first enters contact (as in
        # the simulator); other kinds stay
        objects, alive = {}, {}
        for kind in dict.fromkeys([*cfg.object_kinds, *layout.objects]):
            pts = layout.of(kind)
            objects[kind] = np.broadcast_to(pts, (T, *pts.shape))
            alive[kind] = np.ones((T, len(pts)), bool)
            if kind in cfg.consumed_kinds and len(pts):
                first = first_contact(after, pts, cfg.reach(kind))
                alive[kind] = np.arange(T)[:, None] <= first[None, :]
    else:
        objects, alive, companion = _seen_among(pos, after, layout, cfg, times, subject)
    walkways = () if layout.walkway is None else (layout.walkway,)
    scene = Scene(pos, heading, objects, alive, walkways, np.zeros(T, int), companion)
    return EncodedTrial(observe(scene, cfg), np.asarray(actions), pos, heading)


def _seen_among(
    pos: np.ndarray,
    after: np.ndarray,
    layout: Layout,
    cfg: WorldConfig,
    times: np.ndarray | None,
    subject: str | None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """What the steps of :func:`encode_steps` see in a layout with walls or moving objects:
    each step sees them where they are at its start; an object of a collected kind vanishes
    after the first step that ends within its reach (``WorldConfig.reach``) of where it is
    then. Returns objects, alive and companions per kind (:func:`scene_objects`)."""
    T = len(pos)
    kinds = list(dict.fromkeys([*cfg.object_kinds, *layout.kinds]))
    objects, alive, companion = scene_objects(layout, kinds, pos, times, subject)
    for kind in cfg.consumed_kinds:
        if kind not in objects or not objects[kind].shape[1]:
            continue
        ends, _, _ = scene_objects(layout, [kind], after, times, subject)
        d = np.hypot(*(ends[kind] - after[:, None, :]).transpose(2, 0, 1))  # (T, K)
        hit = alive[kind] & (d < cfg.reach(kind))
        first = np.where(hit.any(axis=0), hit.argmax(axis=0), T)
        alive[kind] = alive[kind] & (np.arange(T)[:, None] <= first[None, :])
    return objects, alive, companion
