"""One trial of a sparse recording as the sparse estimator sees it, and what it needs of a world.

The estimator (:mod:`~bayes_modirl.inference.sparse_fit`) never sees a world: the world
layer hands it a :class:`SparseWorld` (for the package's worlds, ``WorldCandidates`` of the
world layer's ``sparse`` module), which walks a trial's candidate sequences
(:class:`~bayes_modirl.inference.candidates.Candidates`) and turns their states into
features. A :class:`SparseTrial` is immutable: every step of the estimator that chooses
something about a trial (its lattice offset, its step count, the positions its sequences
are walked between) returns new trials with ``dataclasses.replace``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from bayes_modirl.inference.candidates import Candidates, skipped_intervals

if TYPE_CHECKING:
    from bayes_modirl.inference.latent import LatentArrays
    from bayes_modirl.inference.tracking import TrackingArrays

__all__ = [
    "RADIUS_SIGMAS",
    "SparseTrial",
    "SparseWorld",
    "candidate_sets",
    "walker_arrays",
    "with_radius",
]

#: The emission's spreads within which every sequence's end is kept (and at least the
#: 24 nearest per start heading). The likelihood converges with it: on a 3.3 Hz recording
#: of 1200 steps (σ = 3.5 cm) it rises by 97 nats from 24 sequences kept to 72, by 16
#: more to 150 and by 2 more to 300, and too few favour too few steps
#: (docs/real_recordings.md).
RADIUS_SIGMAS = 4.0


class SparseWorld(Protocol):
    """What the sparse estimator needs of a world (built by the world layer)."""

    #: Module names, in order.
    modules: tuple[str, ...]
    #: The model step's length (m).
    step_length: float
    #: The turns' common unit (rad): the heading lattice's spacing.
    lattice_unit: float

    def candidates(self, trial: SparseTrial, offset: float | None = None) -> Candidates:
        """The trial's candidate sequences at its step count, lattice offset (or
        ``offset``), radius and ``keep``, walked between its ``xy`` (their states averaged
        over its ``body_sd`` when set)."""
        ...

    def features(self, states: np.ndarray) -> np.ndarray:
        """Unit Q-value features (..., N, A) of module states (..., N)."""
        ...


@dataclass(frozen=True)
class SparseTrial:
    """One trial's samples, with what the estimator has chosen for it so far.

    Attributes
    ----------
    subject, trial
        Labels.
    t
        Sample times (s), shape (K,), increasing.
    raw_xy
        Recorded positions (m), shape (K, 2).
    layout
        The trial's layout, as the world layer's :class:`SparseWorld` reads it.
    path_steps
        The smoothed path's length in model steps.
    xy
        Where the candidate sequences are walked between, shape (K, 2): the recorded
        samples, the samples less a sinusoidal sway, or the filtered body.
    n_steps
        The model steps from the first sample to the last.
    offset
        The heading lattice's offset (rad); ``offset_ll`` the log likelihood of each
        offset profiled.
    mixture, mixture_probability
        The offsets summed over in the final fit (with the body hidden) and their
        posterior probabilities at the estimate.
    filtered_sd, body_sd
        The filter's sd of the body at each sample (K,), and the sd the sequences'
        states are averaged over (``None``: not averaged).
    radius, keep
        Every sequence ending within ``radius`` (m) of the next position is kept, and at
        least ``keep`` per start heading.
    sway
        The sinusoidal sway taken off the samples: ``(amplitude m, frequency Hz)``.
    unreached
        The share of its intervals that no sequence of the world's actions reaches (set
        by the reach check, with the body hidden).
    """

    subject: str
    trial: str
    t: np.ndarray
    raw_xy: np.ndarray
    layout: Any
    path_steps: float
    xy: np.ndarray
    n_steps: int
    offset: float = 0.0
    offset_ll: Mapping[float, float] = field(default_factory=dict)
    mixture: tuple[float, ...] = ()
    mixture_probability: tuple[float, ...] = ()
    filtered_sd: np.ndarray | None = None
    body_sd: np.ndarray | None = None
    radius: float = 0.0
    keep: int = 24
    sway: tuple[float, float] | None = None
    unreached: float | None = None

    @classmethod
    def new(
        cls,
        subject: str,
        trial: str,
        t: np.ndarray,
        xy: np.ndarray,
        layout: Any,
        path_steps: float,
    ) -> SparseTrial:
        """A trial as recorded, with as many steps as its smoothed path (at least 2)."""
        return cls(subject, trial, t, xy, layout, float(path_steps), xy, max(round(path_steps), 2))

    @property
    def skipped(self) -> np.ndarray:
        """The intervals skipped for their timing at the current count, shape (K − 1,)."""
        return skipped_intervals(self.t, self.n_steps)

    @property
    def duration(self) -> float:
        """From the first sample to the last (s)."""
        return float(self.t[-1] - self.t[0])

    def with_speed(self, speed: float, step_length: float) -> SparseTrial:
        """The trial with its duration times ``speed`` (m/s) over the step length as its
        step count."""
        return replace(self, n_steps=max(round(speed * self.duration / step_length), 2))

    def with_step_ratio(self, ratio: float) -> SparseTrial:
        """The trial with ``ratio`` × the smoothed path's length in steps as its count."""
        return replace(self, n_steps=max(round(ratio * self.path_steps), 2))


def with_radius(
    trials: Sequence[SparseTrial], sigma: float | tuple[float, float] | list[float]
) -> list[SparseTrial]:
    """The trials keeping every sequence within :data:`RADIUS_SIGMAS` × ``sigma``."""
    return [replace(tr, radius=RADIUS_SIGMAS * float(np.max(sigma))) for tr in trials]


def candidate_sets(
    trials: Sequence[SparseTrial], *, mixture: bool
) -> list[tuple[int, SparseTrial, float]]:
    """The candidate sets of :func:`walker_arrays` in order: ``(trial index, trial,
    offset)``, one per trial, or with ``mixture`` one per offset of each trial's mixture."""
    return [
        (k, tr, off)
        for k, tr in enumerate(trials)
        for off in (tr.mixture if mixture and tr.mixture else [tr.offset])
    ]


def walker_arrays(
    trials: Sequence[SparseTrial],
    world: SparseWorld,
    gait_hz: float | None = None,
    *,
    mixture: bool = False,
) -> LatentArrays | TrackingArrays:
    """The likelihood's arrays of a walker's trials: every interval started at its ``xy``
    (:mod:`~bayes_modirl.inference.latent`), or with ``gait_hz`` the body and the gait
    hidden (:mod:`~bayes_modirl.inference.tracking`), the candidates walked between the
    trials' ``xy``; with ``mixture``, one candidate set per offset of each trial's
    ``mixture``. Both are padded to a few shapes, so that the profiles' many candidate
    sets share compiled programs."""
    from bayes_modirl.inference.latent import latent_arrays, padded
    from bayes_modirl.inference.tracking import tracking_arrays

    features: Callable[[np.ndarray], np.ndarray] = world.features
    if gait_hz is None:
        return padded(latent_arrays([world.candidates(tr) for tr in trials], features))
    sets = candidate_sets(trials, mixture=mixture)
    return tracking_arrays(
        [world.candidates(tr, off) for _, tr, off in sets],
        features,
        gait_hz,
        shift=[tr.raw_xy - tr.xy for _, tr, _ in sets],
        groups=[k for k, _, _ in sets],
    )
