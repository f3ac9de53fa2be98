"""Benchmark data: walks simulated in the package's default world with known weights.

Every benchmark fits data from the world the package models (unit Q-tables of the default
walkway world, actions from the joint softmax), so that tree depths, step sizes and posterior
shapes are those a user meets. Trials are the paper's 300 steps long; a data set of T steps is
``ceil(T / 300)`` trials cut to T steps.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pandas as pd

import bayes_modirl as bm

__all__ = ["ETA", "TRIAL_STEPS", "W_TRUE", "qtables", "study_steps", "world_data"]

W_TRUE = (0.5, 0.3, 0.2)
"""True weights (target, obstacle, walkway) of the simulated walker (paper Fig. 2)."""
ETA = 30.0
"""True inverse temperature."""
TRIAL_STEPS = 300
"""Steps per trial (the paper's trajectory length)."""


@cache
def qtables() -> bm.QTables:
    """The default world's unit Q-tables (cached on disk by the package)."""
    return bm.load_qtables()


def world_data(n_steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One subject's feature tensor and actions.

    Parameters
    ----------
    n_steps : int
        Number of steps T.
    seed : int
        Seed of the layouts and the walker.

    Returns
    -------
    F : numpy.ndarray of float64, shape (T, 3, 5)
    actions : numpy.ndarray of int64, shape (T,)
    """
    steps = study_steps(n_subjects=1, n_steps=n_steps, seed=seed)
    return bm.steps_arrays(steps, qtables())


def study_steps(
    n_subjects: int, n_steps: int | np.ndarray, seed: int = 0, weights: np.ndarray | None = None
) -> pd.DataFrame:
    """Encoded steps of several subjects, each cut to its own number of steps.

    Parameters
    ----------
    n_subjects : int
        Number of subjects S.
    n_steps : int or array_like of int, shape (S,)
        Steps per subject.
    seed : int
        Seed of the simulation.
    weights : numpy.ndarray, shape (S, 3), optional
        Each subject's true weights (default :data:`W_TRUE` for all).

    Returns
    -------
    pandas.DataFrame
        The steps table (``subject, trial, step, action, s_<module>``).
    """
    lengths = np.broadcast_to(np.asarray(n_steps, dtype=int), (n_subjects,))
    study = bm.simulate_study(
        W_TRUE if weights is None else weights,
        eta=ETA,
        n_subjects=n_subjects,
        n_trials=math.ceil(int(lengths.max()) / TRIAL_STEPS),
        n_steps=TRIAL_STEPS,
        seed=seed,
        qtables=qtables(),
    )
    steps = study.steps
    order = steps.groupby("subject", sort=False).cumcount()
    keep = order < steps["subject"].map(
        dict(zip(pd.unique(steps["subject"]), lengths, strict=True))
    )
    out = steps[keep].reset_index(drop=True)
    counts = out.groupby("subject", sort=False).size().to_numpy()
    if not np.array_equal(counts, lengths):
        raise RuntimeError(f"simulated fewer steps than asked: {counts} < {lengths}")
    return out
