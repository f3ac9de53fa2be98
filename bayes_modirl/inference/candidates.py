"""The candidate action sequences of a sparse recording, as arrays.

Between two samples of a recording that samples less often than the walker decides, the
world layer walks every sequence of the action set's decisions and keeps those whose end
lies near the next sample, with the module states at each decision (its
``candidate_sequences``). The likelihoods of
:mod:`~bayes_modirl.inference.latent` and :mod:`~bayes_modirl.inference.tracking` see only
these arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MAX_DECISIONS", "Candidates", "sample_steps", "skipped_intervals"]

#: Most decisions between two samples; a longer gap restarts the chain after it.
MAX_DECISIONS = 6


@dataclass(frozen=True)
class Candidates:
    """The action sequences kept for every interval between two samples of one trial.

    Row ``r`` is one sequence, from start heading ``start[r]`` at sample ``interval[r]`` to
    end heading ``end[r]`` at the next sample (both window indices, ``0 … window − 1``).

    Attributes
    ----------
    states
        Module states at each decision, shape (R, S, N) int (S: most decisions per
        interval; padding where ``mask`` is false); with a ``body_sd``, shape
        (R, K, S, N): at K positions of the sequence's start about the one walked from.
    actions
        The sequence's actions, shape (R, S) int.
    mask
        Which decisions exist, shape (R, S) bool.
    sq_dist
        Squared distance (m²) from the sequence's end to the next sample, shape (R,).
    end_offset
        The sequence's end minus the next sample (m), shape (R, 2).
    interval, start, end
        Shape (R,) int each.
    restart
        Whether the chain starts afresh at each interval (the trial's first, and after a
        gap longer than :data:`MAX_DECISIONS` decisions), shape (J,) bool.
    skipped
        The intervals left out for their timing: no decision between the two samples, or
        more than :data:`MAX_DECISIONS` (a gap), shape (J,) bool. An interval neither
        skipped nor with a sequence is one that no sequence reaches.
    times
        Sample times from the first (s), shape (J + 1,).
    normal
        Unit normal (to the left) of the path's direction at each sample, shape (J + 1, 2).
    window
        Number of headings considered at each sample.
    n_steps
        Model steps of the trial.
    offset
        The heading lattice's offset (rad).
    """

    states: np.ndarray
    actions: np.ndarray
    mask: np.ndarray
    sq_dist: np.ndarray
    end_offset: np.ndarray
    interval: np.ndarray
    start: np.ndarray
    end: np.ndarray
    restart: np.ndarray
    skipped: np.ndarray
    times: np.ndarray
    normal: np.ndarray
    window: int
    n_steps: int
    offset: float

    @property
    def n_intervals(self) -> int:
        """Number of intervals J (samples − 1)."""
        return len(self.restart)


def sample_steps(t: np.ndarray, n_steps: int) -> np.ndarray:
    """The model step under way at each sample, shape (K,), for ``n_steps`` equal steps in
    equal time from the first sample (``t``, shape (K,), s) to the last."""
    t = np.asarray(t, float) - float(t[0])
    dt = t[-1] / n_steps
    return np.clip(t / dt, 0.0, n_steps - 1e-9).astype(int)


def skipped_intervals(t: np.ndarray, n_steps: int) -> np.ndarray:
    """The intervals between samples that no sequence is walked over, shape (K − 1,) bool:
    no decision in them, or more than :data:`MAX_DECISIONS` (a gap); they depend on the
    timing alone."""
    n = np.diff(sample_steps(t, n_steps))
    return (n < 1) | (n > MAX_DECISIONS)
