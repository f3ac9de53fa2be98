"""Candidate action sequences between the samples of a sparse recording.

A tracker that samples less often than the walker steps (3.3 Hz against 10 model steps per
second in the default world) sees the net result of two to four decisions between two
samples, not the decisions themselves. Resampling such a path by arc length invents straight
steps and a sharp turn at every sample, and biases η and the weights
(``docs/real_recordings.md``). The likelihood of :mod:`bayes_modirl.inference.latent` sums
over the unobserved decisions instead: a hidden Markov model whose hidden state at each
sample is the walker's heading on the lattice of the action set's turns, and whose
transition from one sample to the next sums, over every sequence of actions, the policy's
probability of the sequence times the density of the next sample given where the sequence
ends.

This module does the geometry, which does not depend on the parameters:

- the walker takes ``n_steps`` equal steps in equal time from the first sample to the last
  (step ``k`` starts at ``t0 + k Δ``);
- its heading lies on the lattice ``offset + m · unit`` (``unit``: the turns' common
  divisor, 15° by default); at each sample only ``2 · half_window + 1`` headings around the
  direction of the path there are considered;
- from a sample, at heading ``m``, every sequence of the actions decided before the next
  sample is walked (the first decision comes where the current step ends); the sequences
  whose end lies nearest the next sample are kept (``keep`` of them per start heading, and
  all within ``radius``), with
  the module states at each of their decisions and the squared distance of their end from
  the next sample.

The next interval starts again from the recorded sample: the positions are taken as known at
the samples (within the emission's ``sigma``), the headings are not.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from bayes_modirl.errors import InputError
from bayes_modirl.inference.candidates import MAX_DECISIONS, Candidates
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.layout import Layout
from bayes_modirl.world.modules import Scene
from bayes_modirl.world.trajectory import first_contact
from bayes_modirl.world.walker import observe

if TYPE_CHECKING:
    from bayes_modirl.inference.sparse_trial import SparseTrial
    from bayes_modirl.world.qtables import QTables

__all__ = ["BODY_POINTS", "WorldCandidates", "candidate_sequences", "lattice_unit"]

#: Positions of a sequence's start at which its decisions' states are observed when the
#: walker's position is uncertain (``body_sd``): half on each of two rings (even, ≥ 6).
BODY_POINTS = 6


def lattice_unit(cfg: WorldConfig) -> tuple[float, np.ndarray]:
    """The turns' common unit (rad) and each action's turn in units.

    Raises
    ------
    InputError
        If the turns are not integer multiples of the smallest non-zero one.
    """
    turns = np.asarray(cfg.turns_rad)
    nonzero = np.abs(turns[np.abs(turns) > 1e-9])
    if not len(nonzero):
        raise InputError("sparse fitting needs at least one action that turns")
    unit = float(nonzero.min())
    k = turns / unit
    if not np.allclose(k, np.round(k), atol=1e-6):
        raise InputError(
            "sparse fitting needs turns that are multiples of the smallest one "
            f"({np.rad2deg(unit):g}°); turns_deg = {list(cfg.turns_deg)}"
        )
    return unit, np.round(k).astype(int)


@cache
def _sequences(n: int, n_actions: int) -> np.ndarray:
    return np.array(list(itertools.product(range(n_actions), repeat=n)), int).reshape(-1, n)


def _ring(body_sd: np.ndarray, interval: np.ndarray) -> list[np.ndarray]:
    """The :data:`BODY_POINTS` displacements of each decision's sequence start, at its
    interval's start sample: equally spaced in angle, alternately on rings of radius
    ``sd`` and ``√3 · sd`` (mean 0, covariance ``sd² I``), turned by the golden angle per
    interval; a list of (P, 2) arrays."""
    golden = np.pi * (3.0 - np.sqrt(5.0))
    sd = body_sd[interval]
    out = []
    for k in range(BODY_POINTS):
        r = sd * (1.0 if k % 2 == 0 else np.sqrt(3.0))
        a = golden * interval + 2 * np.pi * k / BODY_POINTS
        out.append(np.stack([r * np.cos(a), r * np.sin(a)], axis=1))
    return out


def candidate_sequences(
    t: np.ndarray,
    xy: np.ndarray,
    layout: Layout,
    cfg: WorldConfig,
    n_steps: int,
    offset: float,
    *,
    half_window: int = 3,
    keep: int = 24,
    radius: float = 0.0,
    body_sd: np.ndarray | None = None,
) -> Candidates:
    """Walk every action sequence between consecutive samples and keep the closest.

    Parameters
    ----------
    t
        Sample times (s), shape (K,), strictly increasing.
    xy
        Recorded positions (m), shape (K, 2).
    layout
        The trial's walkway and objects.
    cfg
        World configuration (step length, action set, modules).
    n_steps
        Number of model steps from the first sample to the last.
    offset
        Offset (rad) of the heading lattice.
    half_window
        Headings considered on each side of the path's direction at a sample.
    keep
        Sequences kept per interval and start heading (the nearest to the next sample).
    radius
        Also kept: every sequence whose end lies within ``radius`` (m) of the next sample
        (a few of the emission's spreads, so that the sum over the sequences converges).
    body_sd
        The uncertainty (sd per axis, m) of the walker's position at each sample, shape
        (K,): the decisions' states are then observed with each sequence's start moved
        to :data:`BODY_POINTS` points about it with that covariance, so that the
        likelihood averages the policy over where the walker was.

    Returns
    -------
    Candidates
    """
    if not layout.only_points:
        raise InputError(
            "sparse fits among walls or moving objects are not supported yet (the layout has "
            "objects of another form than points that do not move); encode the recording "
            "and use fit"
        )
    t = np.asarray(t, float) - float(t[0])
    xy = np.asarray(xy, float)
    unit, k_turn = lattice_unit(cfg)
    turns = k_turn * unit
    L = cfg.step_length
    dt = t[-1] / n_steps
    u = np.clip(t / dt, 0.0, n_steps - 1e-9)
    step_of = u.astype(int)
    frac = u - step_of
    # the path's direction at each sample: the mean of the chords on either side
    z = np.exp(1j * np.arctan2(*np.diff(xy, axis=0).T[::-1]))
    direction = np.unwrap(np.angle(np.concatenate([z[:1], z[:-1] + z[1:], z[-1:]])))
    centre = np.round((direction - offset) / unit).astype(int)
    W = 2 * half_window + 1
    touched, kinds = _touched(t, xy, n_steps, dt, layout, cfg)
    J = len(t) - 1
    restart = np.zeros(J, bool)
    restart[0] = True
    skipped = np.zeros(J, bool)
    S = int(min(MAX_DECISIONS, max(1, np.diff(step_of).max())))
    lattice = _Lattice(offset, unit, turns, k_turn, L, half_window, keep, radius)
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("pos", "head", "step", "act", "mask", "d2", "off", "j", "m", "e")
    }
    for j in range(J):
        n = int(step_of[j + 1] - step_of[j])
        walks = None
        if 1 <= n <= S:
            walks = _interval_walks(lattice, n, xy[j : j + 2], frac[j : j + 2], centre[j : j + 2])
        else:
            skipped[j] = True
        if walks is None:
            if j + 1 < J:
                restart[j + 1] = True
            continue
        pad = ((0, 0), (0, S - n))
        rows = len(walks["d2"])
        parts["pos"].append(np.pad(walks["pos"], (*pad, (0, 0))))
        parts["head"].append(np.pad(walks["head"], pad))
        parts["step"].append(np.pad(step_of[j] + 1 + np.arange(n)[None].repeat(rows, 0), pad))
        parts["act"].append(np.pad(walks["act"], pad))
        parts["mask"].append(np.pad(np.ones((rows, n), bool), pad))
        parts["j"].append(np.full(rows, j))
        for k in ("d2", "off", "m", "e"):
            parts[k].append(walks[k])
    if not parts["j"]:
        raise InputError("no action sequence of the model reaches the recorded samples")
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    mask = cat["mask"]
    return Candidates(
        states=_decision_states(cat, layout, cfg, touched, kinds, body_sd),
        actions=cat["act"],
        mask=mask,
        sq_dist=cat["d2"],
        end_offset=cat["off"],
        interval=cat["j"],
        start=cat["m"],
        end=cat["e"],
        restart=restart,
        skipped=skipped,
        times=t,
        normal=np.stack([-np.sin(direction), np.cos(direction)], axis=1),
        window=W,
        n_steps=int(n_steps),
        offset=float(offset),
    )


class _Lattice(NamedTuple):
    """The heading lattice and the walks' settings of :func:`candidate_sequences`."""

    offset: float
    unit: float
    turns: np.ndarray  # (A,) rad
    k_turn: np.ndarray  # (A,) lattice units
    L: float
    half_window: int
    keep: int
    radius: float


def _touched(
    t: np.ndarray, xy: np.ndarray, n_steps: int, dt: float, layout: Layout, cfg: WorldConfig
) -> tuple[dict[str, np.ndarray], list[str]]:
    """Which objects of a consumed kind are gone at each step, touched along the samples'
    straight path (per kind, the first contact's step), and every kind the decisions see."""
    tau = np.arange(n_steps + 1) * dt
    path = np.stack([np.interp(tau, t, xy[:, 0]), np.interp(tau, t, xy[:, 1])], axis=1)
    kinds = list(dict.fromkeys([*cfg.object_kinds, *layout.objects]))
    touched = {}
    for kind in kinds:
        pts = layout.of(kind)
        if kind in cfg.consumed_kinds and len(pts):
            touched[kind] = first_contact(path[1:], pts, cfg.contact_radius)
    return touched, kinds


def _interval_walks(
    lat: _Lattice, n: int, xy: np.ndarray, frac: np.ndarray, centre: np.ndarray
) -> dict[str, np.ndarray] | None:
    """Every sequence of ``n`` actions from each start heading of the window at a sample
    (``xy``, ``frac``, ``centre``: this sample's and the next's), the nearest to the next
    sample kept; ``None`` when none ends inside the next sample's window."""
    W = 2 * lat.half_window + 1
    seqs = _sequences(n, len(lat.turns))  # (Q, n)
    m = centre[0] + np.arange(-lat.half_window, lat.half_window + 1)  # (W,)
    h0 = lat.offset + m * lat.unit
    h = h0[:, None, None] + np.cumsum(lat.turns[seqs], axis=1)[None]  # (W, Q, n) after turns
    step = lat.L * np.stack([np.cos(h), np.sin(h)], axis=-1)  # (W, Q, n, 2)
    first = xy[0] + (1.0 - frac[0]) * lat.L * np.stack([np.cos(h0), np.sin(h0)], axis=-1)
    walked = np.cumsum(step, axis=2)
    last = first[:, None] if n == 1 else first[:, None] + walked[:, :, -2]  # the last decision's
    end = last + frac[1] * step[:, :, -1]
    d2 = np.sum((end - xy[1]) ** 2, axis=-1)  # (W, Q)
    m_end = m[:, None] + lat.k_turn[seqs].sum(axis=1)[None] - centre[1] + lat.half_window
    d2 = np.where((m_end >= 0) & (m_end < W), d2, np.inf)
    order = np.argsort(d2, axis=1)  # (W, Q)
    near = np.take_along_axis(d2, order, axis=1)
    keep = (np.arange(len(seqs)) < lat.keep)[None] | (near <= lat.radius**2)
    wi, rank = np.nonzero(keep & np.isfinite(near))
    if not len(wi):
        return None
    qi = order[wi, rank]
    # where each kept sequence takes its decisions, and the heading before each
    at = first[wi, None] + np.concatenate(
        [np.zeros_like(walked[wi, qi, :1]), walked[wi, qi, :-1]], 1
    )
    before = np.concatenate([h0[wi, None], h[wi, qi, :-1]], axis=1)
    return {
        "pos": at,
        "head": before,
        "act": seqs[qi],
        "d2": d2[wi, qi],
        "off": end[wi, qi] - xy[1],
        "m": wi,
        "e": m_end[wi, qi],
    }


def _decision_states(
    cat: dict[str, np.ndarray],
    layout: Layout,
    cfg: WorldConfig,
    touched: dict[str, np.ndarray],
    kinds: list[str],
    body_sd: np.ndarray | None,
) -> np.ndarray:
    """The module states at every kept sequence's decisions: (R, S, N), or with
    ``body_sd`` (R, BODY_POINTS, S, N), observed at each point about the sequence's start.

    ``cat`` holds the sequences' ``pos`` (R, S, 2), ``head`` (R, S), ``step`` (R, S),
    ``mask`` (R, S) and ``j`` (R,); ``touched`` the step at which each consumed object of a
    kind is first touched along the samples' path."""
    R, S = cat["mask"].shape
    mask = cat["mask"]
    pos = cat["pos"][mask]  # (P, 2): every real decision
    step_index = cat["step"][mask]
    P = len(pos)
    objects = {k: np.broadcast_to(layout.of(k), (P, *layout.of(k).shape)) for k in kinds}
    alive = {
        k: (step_index[:, None] <= touched[k][None])
        if k in touched
        else np.ones((P, len(layout.of(k))), bool)
        for k in kinds
    }
    walkways = () if layout.walkway is None else (layout.walkway,)
    head = cat["head"][mask]
    if body_sd is None:
        states = np.zeros((R, S, len(cfg.modules)), int)
        states[mask] = observe(Scene(pos, head, objects, alive, walkways, np.zeros(P, int)), cfg)
        return states
    interval = np.broadcast_to(cat["j"][:, None], mask.shape)[mask]  # (P,)
    states = np.zeros((R, BODY_POINTS, S, len(cfg.modules)), int)
    for k, d in enumerate(_ring(np.asarray(body_sd, float), interval)):
        scene = Scene(pos + d, head, objects, alive, walkways, np.zeros(P, int))
        states[:, k][mask] = observe(scene, cfg)
    return states


@dataclass(frozen=True)
class WorldCandidates:
    """A world as the sparse estimator sees it
    (:class:`~bayes_modirl.inference.sparse_trial.SparseWorld`): the candidate sequences of
    a trial (whose ``layout`` is a :class:`~bayes_modirl.world.layout.Layout`) walked by
    :func:`candidate_sequences`, and the unit Q-tables' features.

    Raises
    ------
    InputError
        On construction, when the turns are not multiples of the smallest
        (:func:`lattice_unit`), or the world has speeds in its action set.
    """

    cfg: WorldConfig
    qtables: QTables

    def __post_init__(self) -> None:
        lattice_unit(self.cfg)
        if self.cfg.speeds:
            raise InputError(
                "sparse fits walk the turns at one speed; this world has speeds in its "
                f"action set (speeds = {list(self.cfg.speeds)}): encode the recording (one "
                "model step per step_seconds) and use fit"
            )

    @property
    def modules(self) -> tuple[str, ...]:
        return tuple(self.cfg.module_names)

    @property
    def step_length(self) -> float:
        return float(self.cfg.step_length)

    @property
    def lattice_unit(self) -> float:
        return lattice_unit(self.cfg)[0]

    def candidates(self, trial: SparseTrial, offset: float | None = None) -> Candidates:
        """The trial's candidate sequences at its count, offset (or ``offset``), radius and
        ``keep``, walked between its ``xy``, their states averaged over its ``body_sd``."""
        return candidate_sequences(
            trial.t, trial.xy, trial.layout, self.cfg, trial.n_steps,
            trial.offset if offset is None else offset, keep=trial.keep,
            radius=trial.radius, body_sd=trial.body_sd,
        )  # fmt: skip

    def features(self, states: np.ndarray) -> np.ndarray:
        """The unit Q-tables' features (..., N, A) of module states (..., N)."""
        return self.qtables.features(states)
