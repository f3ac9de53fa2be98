"""Which trials of a sparse fit the world's actions do not explain.

With the body hidden, every interval's nearest candidate sequence is measured against the
filter's predictive spread (:func:`~bayes_modirl.inference.tracking.interval_terms`):
:func:`check_reach` finds the trials whose samples no sequence of the world's actions
reaches, or whose likelihood lies far below the walker's other trials, and raises
:class:`UnexplainedTrials` with what it measured; the workflow layer adds what would
explain them (larger turns, a stop) from the world it knows.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from bayes_modirl.errors import FitError
from bayes_modirl.inference.sparse_trial import SparseTrial, candidate_sets

if TYPE_CHECKING:
    from bayes_modirl.inference.tracking import TrackingArrays

__all__ = [
    "REACH_NOISE_M",
    "REACH_SD",
    "TRIAL_DEFICIT_NATS",
    "UNREACHED_SHARE",
    "Reach",
    "UnexplainedTrials",
    "check_reach",
]

#: With the body hidden: an interval is *unreached* when no sequence of the world's
#: actions predicts its next sample within this many sd of the filter's predictive
#: spread (a squared Mahalanobis distance beyond 25: the walker's own sequence lies that
#: far with probability 4e-6); a trial with more than :data:`UNREACHED_SHARE` of its
#: intervals unreached is one the world's actions cannot explain, and its walker is not
#: fitted (:class:`UnexplainedTrials`).
REACH_SD = 5.0
UNREACHED_SHARE = 0.05
#: The tracker noise (m) at most assumed when judging reach: a head tracker's noise and
#: gait sway together (3.5 cm). A noise estimated larger than this absorbs misses that
#: the world's actions leave, and is itself reported.
REACH_NOISE_M = 0.035
#: ... or whose log likelihood per interval lies this far below the walker's median
#: trial's (nats; trials of one walker differ by a fraction of a nat per interval).
TRIAL_DEFICIT_NATS = 3.0


@dataclass(frozen=True)
class Reach:
    """How well one trial's best-explained candidate set reaches its samples."""

    unreached: np.ndarray  # (J,) bool: beyond REACH_SD of every sequence
    timed: int  # intervals not skipped for their timing
    median_sd: float  # the nearest sequence's median distance, in predictive sd
    per_interval: float  # log likelihood per timed interval (nats)

    @property
    def share(self) -> float:
        return float(self.unreached.sum() / max(self.timed, 1))


class UnexplainedTrials(FitError):
    """A walker's trials that the world's actions do not explain.

    Attributes
    ----------
    bad : list of (SparseTrial, Reach)
        The trials, each with what was measured.
    trials : list of SparseTrial
        All the walker's trials.
    typical : float
        The walker's median trial's log likelihood per interval (nats).
    noise : float or None
        The tracker noise estimated (m), when it came out above :data:`REACH_NOISE_M`
        (the samples explained as noise); ``None`` otherwise.
    """

    def __init__(
        self,
        bad: list[tuple[SparseTrial, Reach]],
        trials: list[SparseTrial],
        typical: float,
        noise: float | None,
    ) -> None:
        self.bad, self.trials, self.typical, self.noise = bad, trials, typical, noise
        super().__init__(self.facts())

    def facts(self) -> str:
        """Which trials, and how far their samples lie from every sequence."""
        parts = []
        for tr, r in self.bad:
            part = (
                f"trial {tr.trial}: {r.unreached.sum()} of {r.timed} intervals "
                f"({r.share:.0%}) end more than {REACH_SD:g} predictive sd from every "
                f"sequence of the world's actions (median {r.median_sd:.3g} sd), "
                f"{r.per_interval:.3g} nats per interval"
            )
            deficit = self.typical - r.per_interval
            if len(self.trials) > 1 and deficit > TRIAL_DEFICIT_NATS:
                part += f" ({deficit:.3g} below the walker's median trial)"
            parts.append(part)
        text = "; ".join(parts)
        if self.noise is None:
            return text
        return (
            f"the tracker noise comes out at {100 * self.noise:.2g} cm, more than a head "
            f"tracker's noise and gait sway together ({100 * REACH_NOISE_M:g} cm): the "
            "samples are explained as noise, not by the world's actions; at that noise " + text
        )


def _reach_per_trial(
    trials: list[SparseTrial], ell: np.ndarray, misses: np.ndarray, *, mixture: bool
) -> dict[int, Reach]:
    """Each trial's best-explained candidate set's :class:`Reach`, by trial index."""
    found: dict[int, Reach] = {}
    base = 0
    for k, tr, _ in candidate_sets(trials, mixture=mixture):
        n = len(tr.t) - 1
        m, v = misses[base : base + n], ell[base : base + n]
        base += n
        timed = ~tr.skipped
        total = int(timed.sum())
        reach = Reach(
            unreached=timed & ~(m <= REACH_SD**2),
            timed=total,
            median_sd=float(np.sqrt(np.median(np.minimum(m[timed], 1e12)))) if total else 0.0,
            per_interval=float(v[timed].sum() / max(total, 1)),
        )
        if k not in found or reach.per_interval > found[k].per_interval:
            found[k] = reach
    return found


def check_reach(
    trials: list[SparseTrial],
    arrays: TrackingArrays,
    est: dict[str, Any],
    *,
    mixture: bool,
) -> tuple[list[SparseTrial], list[str]]:
    """Find the trials that the world's actions do not explain, at the estimate.

    Per trial (its best-explained candidate set): the share of its intervals that no
    sequence reaches (:data:`REACH_SD`, with the tracker noise at most
    :data:`REACH_NOISE_M`), and its log likelihood per interval. A trial with more than
    :data:`UNREACHED_SHARE` unreached, or whose log likelihood per interval lies more than
    :data:`TRIAL_DEFICIT_NATS` below the walker's median trial (a shared tracker noise
    grown to absorb it), raises :class:`UnexplainedTrials`, and so does a tracker noise
    estimated above :data:`REACH_NOISE_M` (naming the trials that miss most).

    Returns
    -------
    trials : list of SparseTrial
        With their ``unreached`` share set.
    notes : list of str
        A warning for each trial with a few unreached intervals.
    """
    from bayes_modirl.inference.tracking import interval_terms

    noise = float(est["sigma"])
    ell, misses = interval_terms(arrays, est, noise)
    if noise > REACH_NOISE_M:  # the misses at a tracker's noise: one more filter pass
        _, misses = interval_terms(arrays, est, REACH_NOISE_M)
    found = _reach_per_trial(trials, ell, misses, mixture=mixture)
    typical = float(np.median([r.per_interval for r in found.values()]))
    trials = [replace(tr, unreached=found[k].share) for k, tr in enumerate(trials)]
    notes, bad = [], []
    for k, tr in enumerate(trials):
        r = found[k]
        deficit = typical - r.per_interval if len(trials) > 1 else 0.0
        if r.share > UNREACHED_SHARE or deficit > TRIAL_DEFICIT_NATS:
            bad.append((tr, r))
        elif r.unreached.any():
            notes.append(
                f"trial {tr.trial}: {r.unreached.sum()} of {r.timed} intervals end more than "
                f"{REACH_SD:g} sd from every sequence of the world's actions"
            )
    if noise > REACH_NOISE_M:
        # the noise absorbed the misses: name the trials that miss most at a tracker's noise
        ranked = sorted(found, key=lambda k: -found[k].share)
        bad = bad or [(trials[k], found[k]) for k in ranked if found[k].unreached.any()]
        bad = bad or [(trials[k], found[k]) for k in ranked]
        raise UnexplainedTrials(bad, trials, typical, noise)
    if bad:
        raise UnexplainedTrials(bad, trials, typical, None)
    return trials, notes
