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
    n = np.diff(step_of)  # decisions in each interval
    S = int(min(MAX_DECISIONS, max(1, n.max())))
    lattice = _Lattice(offset, unit, turns, k_turn, L, half_window, keep, radius)
    skipped = (n < 1) | (n > S)
    parts = []
    for count in np.unique(n[~skipped]):
        js = np.flatnonzero(n == count)
        for chunk in np.array_split(js, -(-len(js) * _walk_size(lattice, count) // WALK_BATCH)):
            walks = _interval_walks(lattice, int(count), xy, frac, centre, chunk)
            if walks is not None:
                walks["step"] = step_of[walks["j"]][:, None] + 1 + np.arange(count)[None]
                parts.append({k: _decisions(v, S) if k in _PER_DECISION else v
                              for k, v in walks.items()})  # fmt: skip
    if not parts:
        raise InputError("no action sequence of the model reaches the recorded samples")
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.argsort(cat["j"], kind="stable")  # the rows in interval order
    cat = {k: v[order] for k, v in cat.items()}
    reached = np.zeros(J, bool)
    reached[cat["j"]] = True
    restart[1:] |= ~reached[:-1]  # the chain restarts after an interval no sequence reached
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


#: Most elements (intervals × start headings × sequences × decisions) walked at once.
WALK_BATCH = 1 << 21

#: The walks' arrays with one entry per decision (padded to the trial's most decisions).
_PER_DECISION = ("pos", "head", "step", "act", "mask")


def _walk_size(lat: _Lattice, n: int) -> int:
    """Elements one interval of ``n`` decisions walks (start headings × sequences × n)."""
    return (2 * lat.half_window + 1) * len(lat.turns) ** n * n


def _decisions(a: np.ndarray, S: int) -> np.ndarray:
    """Per-decision rows (R, n, ...) padded with zeros to S decisions."""
    return np.pad(a, ((0, 0), (0, S - a.shape[1])) + ((0, 0),) * (a.ndim - 2))


def _interval_walks(
    lat: _Lattice,
    n: int,
    xy: np.ndarray,
    frac: np.ndarray,
    centre: np.ndarray,
    js: np.ndarray,
) -> dict[str, np.ndarray] | None:
    """Every sequence of ``n`` actions from each start heading of the window at the first
    sample of each interval ``js`` (Jn,), the nearest to its next sample kept; ``None``
    when none of them has a sequence that ends inside its next sample's window.

    ``xy``, ``frac`` and ``centre`` are the trial's samples (K, 2), their fractions of a
    step and their lattice headings (K,). Returns per kept sequence (R rows, in the order
    of ``js``, then start heading, then distance): ``pos`` (R, n, 2) and ``head`` (R, n)
    where and with which heading it takes each decision, ``act`` (R, n), ``mask``
    (R, n), ``d2``, ``off`` (R, 2), its start and end heading ``m`` and ``e``, and its
    interval ``j`` (R,)."""
    W = 2 * lat.half_window + 1
    seqs = _sequences(n, len(lat.turns))  # (Q, n)
    p0, p1 = xy[js], xy[js + 1]  # (Jn, 2)
    m = centre[js, None] + np.arange(-lat.half_window, lat.half_window + 1)  # (Jn, W)
    h0 = lat.offset + m * lat.unit
    h = h0[..., None, None] + np.cumsum(lat.turns[seqs], axis=1)  # (Jn, W, Q, n) after turns
    step = lat.L * np.stack([np.cos(h), np.sin(h)], axis=-1)  # (Jn, W, Q, n, 2)
    first = p0[:, None] + (1.0 - frac[js])[:, None, None] * lat.L * np.stack(
        [np.cos(h0), np.sin(h0)], axis=-1
    )  # (Jn, W, 2)
    walked = np.cumsum(step, axis=3)
    last = first[:, :, None] if n == 1 else first[:, :, None] + walked[..., -2, :]
    end = last + frac[js + 1][:, None, None, None] * step[..., -1, :]  # (Jn, W, Q, 2)
    d2 = np.sum((end - p1[:, None, None]) ** 2, axis=-1)  # (Jn, W, Q)
    m_end = m[..., None] + lat.k_turn[seqs].sum(axis=1) - centre[js + 1, None, None]
    m_end = m_end + lat.half_window
    d2 = np.where((m_end >= 0) & (m_end < W), d2, np.inf)
    order = np.argsort(d2, axis=2)
    near = np.take_along_axis(d2, order, axis=2)
    keep = (np.arange(len(seqs)) < lat.keep) | (near <= lat.radius**2)
    ji, wi, rank = np.nonzero(keep & np.isfinite(near))
    if not len(ji):
        return None
    qi = order[ji, wi, rank]
    # where each kept sequence takes its decisions, and the heading before each
    at = first[ji, wi, None] + np.concatenate(
        [np.zeros_like(walked[ji, wi, qi, :1]), walked[ji, wi, qi, :-1]], 1
    )
    before = np.concatenate([h0[ji, wi, None], h[ji, wi, qi, :-1]], axis=1)
    return {
        "pos": at,
        "head": before,
        "act": seqs[qi],
        "mask": np.ones((len(qi), n), bool),
        "d2": d2[ji, wi, qi],
        "off": end[ji, wi, qi] - p1[ji],
        "m": wi,
        "e": m_end[ji, wi, qi],
        "j": js[ji],
    }


def _decision_keys(cat: dict[str, np.ndarray]) -> np.ndarray:
    """One integer per real decision (P,), equal for decisions at the same place: the
    same interval ``j``, start heading ``m``, decision index and actions before it."""
    mask, act = cat["mask"], cat["act"]
    S = mask.shape[1]
    base = int(act.max(initial=0)) + 2
    digits = (act + 1) * base ** np.arange(S, dtype=np.int64)  # (R, S)
    prefix = np.concatenate([np.zeros((len(act), 1), np.int64), np.cumsum(digits, 1)[:, :-1]], 1)
    where = (cat["j"] * (int(cat["m"].max(initial=0)) + 1) + cat["m"])[:, None] * S + np.arange(S)
    return (where * base**S + prefix)[mask]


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
    # the sequences of an interval share their first decisions: a decision's position,
    # heading and step follow from its interval, start heading and the actions before it,
    # and each distinct one is observed once
    _, first, inverse = np.unique(_decision_keys(cat), return_index=True, return_inverse=True)
    pos = cat["pos"][mask][first]
    head = cat["head"][mask][first]
    step_index = cat["step"][mask][first]
    interval = np.broadcast_to(cat["j"][:, None], mask.shape)[mask][first]
    P = len(pos)
    objects = {k: np.broadcast_to(layout.of(k), (P, *layout.of(k).shape)) for k in kinds}
    alive = {
        k: (step_index[:, None] <= touched[k][None])
        if k in touched
        else np.ones((P, len(layout.of(k))), bool)
        for k in kinds
    }
    walkways = () if layout.walkway is None else (layout.walkway,)
    if body_sd is None:
        states = np.zeros((R, S, len(cfg.modules)), int)
        seen = observe(Scene(pos, head, objects, alive, walkways, np.zeros(P, int)), cfg)
        states[mask] = seen[inverse]
        return states
    states = np.zeros((R, BODY_POINTS, S, len(cfg.modules)), int)
    for k, d in enumerate(_ring(np.asarray(body_sd, float), interval)):
        scene = Scene(pos + d, head, objects, alive, walkways, np.zeros(P, int))
        states[:, k][mask] = observe(scene, cfg)[inverse]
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
