"""Reference: the paper's Algorithm 1 (Gridwalk) as a plain NumPy loop.

This is the program a user would write from the paper without this package, kept
deliberately straightforward: one chain, one Python iteration per step, and the
log-likelihood of each proposed weight vector computed afresh with NumPy over all T steps
(vectorised over steps, as anyone would). The prior is flat, ``Dirichlet(1)``, which is
uniform over the grid, so the Metropolis ratio of line 6 is the likelihood ratio.

Two proposals, as in :mod:`bayes_modirl.inference.gridwalk`: ``"uniform"`` (line 4 as printed:
any grid point) and ``"neighbour"`` (move ``delta`` from one module to another; a move off
the simplex is rejected).
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["grid_weights", "gridwalk", "log_likelihood"]


def grid_weights(n_modules: int, delta: float) -> np.ndarray:
    """Every weight vector with coordinates in multiples of ``delta`` summing to one.

    Returns
    -------
    numpy.ndarray, shape (G, N)
    """
    k = round(1 / delta)
    counts = [c for c in itertools.product(range(k + 1), repeat=n_modules) if sum(c) == k]
    return np.array(counts, dtype=float) / k


def log_likelihood(F: np.ndarray, actions: np.ndarray, w: np.ndarray, eta: float) -> float:
    """Joint-softmax log-likelihood of the actions (paper Eqs. 10 and 13).

    Parameters
    ----------
    F : numpy.ndarray, shape (T, N, A)
    actions : numpy.ndarray of int, shape (T,)
    w : numpy.ndarray, shape (N,)
    eta : float
    """
    logits = eta * np.einsum("tna,n->ta", F, w)
    top = logits.max(axis=1, keepdims=True)
    log_norm = top[:, 0] + np.log(np.exp(logits - top).sum(axis=1))
    return float(np.sum(logits[np.arange(len(actions)), actions] - log_norm))


def gridwalk(
    F: np.ndarray,
    actions: np.ndarray,
    eta: float,
    *,
    delta: float = 0.05,
    n_steps: int = 10_000,
    proposal: str = "neighbour",
    seed: int = 0,
) -> np.ndarray:
    """Run one Gridwalk chain.

    Parameters
    ----------
    F : numpy.ndarray, shape (T, N, A)
        Unit Q-values.
    actions : numpy.ndarray of int, shape (T,)
    eta : float
        Known inverse temperature.
    delta : float
        Grid step (``1/delta`` an integer).
    n_steps : int
        Number of Metropolis steps; every step is kept (no burn-in).
    proposal : {"neighbour", "uniform"}
    seed : int

    Returns
    -------
    numpy.ndarray, shape (n_steps, N)
        The chain's weights after each step.
    """
    if proposal not in ("neighbour", "uniform"):
        raise ValueError(f"proposal must be 'neighbour' or 'uniform', got {proposal!r}")
    rng = np.random.default_rng(seed)
    k = round(1 / delta)
    n_modules = F.shape[1]
    grid = grid_weights(n_modules, delta)
    w = grid[rng.integers(len(grid))]  # line 1: a draw from the (flat) prior
    log_p = log_likelihood(F, actions, w, eta)
    draws = np.empty((n_steps, n_modules))
    for i in range(n_steps):
        if proposal == "uniform":
            candidate = grid[rng.integers(len(grid))]
        else:
            to, source = rng.choice(n_modules, size=2, replace=False)
            candidate = w.copy()
            candidate[to] += 1 / k
            candidate[source] -= 1 / k
        if candidate.min() > -1e-9:  # off the simplex: rejected
            candidate = np.round(candidate * k) / k
            log_p_candidate = log_likelihood(F, actions, candidate, eta)
            if np.log(rng.random()) < log_p_candidate - log_p:  # lines 6-10
                w, log_p = candidate, log_p_candidate
        draws[i] = w
    return draws
