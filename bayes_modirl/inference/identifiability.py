r"""Checks that the data can identify the module weights, and a warning when they cannot.

The likelihood depends on the weights only through the action logits
``eta * sum_n w_n F[t, n, a]``, and softmax ignores what is common to all actions. With the
*centred* features ``X[t, a, n] = F[t, n, a] - mean_b F[t, n, b]`` stacked into a
``(T * A, N)`` matrix, two weight vectors give the same action probabilities at every step
exactly when their difference ``d`` (times eta) satisfies ``X d = 0``. So:

- eta free (only ``beta = eta * w`` is identified): the weights are not identified when
  ``X`` has a null space;
- eta fixed (``w`` on the simplex): they are not identified when a null vector of ``X`` sums
  to zero (a change of the weights that keeps their sum changes nothing).

A module whose unit Q-values are equal for every action at every step (a zero column of
``X``) carries no information about the chosen actions: with eta free its weight is not
identified at all; with eta fixed it is pinned only by the sum-to-one constraint, as one
minus the other weights, i.e. by how deterministically the *other* modules' preferences are
followed.

A module whose values differ across the actions on only a few steps (fewer than
:data:`RARE_SHARE` of them, e.g. walls that people keep metres from) is informative there
alone: its weight rests on those steps, and with eta free a weight that changes almost no
action probability can trade with eta. The check names it with its share of steps.

Two more situations make the data nearly uninformative:

- every observed action is the same;
- the observed actions are *separable* (eta free): some non-negative ``beta`` makes every
  chosen action at least as good as every other one, strictly somewhere. The likelihood then
  grows without bound as eta grows, so eta's posterior follows its prior's upper tail and no
  maximum-likelihood estimate exists. Found by a small linear programme.

With free discount factors (:mod:`bayes_modirl.inference.gamma_splines`) there is one more question:
how much the data say about each module's γ. A module's γ changes only how its Q-values
differ along the way to (or away from) its object, so a module whose states barely change,
or whose weight is small, leaves its γ where the prior put it. :func:`gamma_problems` flags
every module whose posterior sd of γ is above :data:`GAMMA_WEAK_RATIO` of the prior's sd
(the uniform prior on ``[low, high]`` has sd ``(high - low) / sqrt(12)``): its γ is weakly
identified and its interval mostly restates the prior. A maximum-likelihood fit is judged
the same way by the Laplace standard error of its γ.

:func:`identifiability_problems` returns these as sentences; :func:`warn_identifiability`
issues them as an :class:`IdentifiabilityWarning`. The estimators still return finite
numbers in all these cases; the warning says how far to trust them.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import scipy.optimize

__all__ = [
    "GAMMA_WEAK_RATIO",
    "RARE_SHARE",
    "IdentifiabilityWarning",
    "gamma_problems",
    "identifiability_problems",
    "warn_identifiability",
]

GAMMA_WEAK_RATIO: float = 0.5
"""Posterior sd of a free γ, as a fraction of its prior sd, above which it is weakly identified.

Half the prior's sd means the data have at most quartered the prior's variance; an
informative fit of 1,200 steps of the default world gives ratios of 0.1-0.2 for the target
and the walkway, and 0.9-1 for an obstacle that is seldom near.
"""

MAX_SEPARATION_ROWS: int = 500_000
"""Largest linear programme (steps x other actions) solved for the separation check."""

RARE_SHARE: float = 0.01
"""Share of steps below which a module that tells the actions apart somewhere is named as
informative on few steps."""

RANK_RTOL: float = 1e-6
"""Singular values of the centred design below this fraction of the largest count as zero."""


class IdentifiabilityWarning(UserWarning):
    """The data cannot (or can barely) identify the module weights."""


def _centred_design(F: np.ndarray) -> np.ndarray:
    """``X[t, a, n] = F[t, n, a] - mean_b F[t, n, b]``, shape (T, A, N), in float64."""
    F = np.asarray(F, dtype=np.float64)
    return np.moveaxis(F - F.mean(axis=2, keepdims=True), 1, 2)


def _tolerance(F: np.ndarray) -> float:
    """Largest action spread that counts as none: rounding error of ``F``'s dtype."""
    scale = max(1.0, float(np.max(np.abs(F))))
    eps = np.finfo(F.dtype).eps if np.issubdtype(F.dtype, np.floating) else np.finfo(float).eps
    return 64 * float(eps) * scale


def _gram_and_spread(F: np.ndarray, chunk: int = 65_536) -> tuple[np.ndarray, np.ndarray]:
    """``X^T X`` (N, N) of the stacked centred design and each step's largest ``|X|`` per
    module (T, N).

    Accumulated over chunks of steps, so the centred design is held one chunk at a time.
    """
    N = F.shape[1]
    gram = np.zeros((N, N))
    per_step = np.zeros((len(F), N))
    for start in range(0, len(F), chunk):
        X = _centred_design(F[start : start + chunk])  # (t, A, N)
        flat = X.reshape(-1, N)
        gram += flat.T @ flat
        per_step[start : start + chunk] = np.abs(X).max(axis=1)
    return gram, per_step


def _null_space(gram: np.ndarray, rtol: float = RANK_RTOL) -> np.ndarray:
    """Orthonormal basis (N, k) of the null space of ``X`` from its Gram matrix ``X^T X``.

    Directions whose singular value is below ``rtol`` times the largest count as null.
    """
    eigenvalues, vectors = np.linalg.eigh(gram)
    largest = max(float(eigenvalues[-1]), 0.0)
    return vectors[:, eigenvalues <= (rtol**2) * largest] if largest > 0 else vectors


def _separable(X: np.ndarray, actions: np.ndarray) -> bool:
    """Is there ``beta >= 0`` making every chosen action weakly best, strictly somewhere?"""
    T, A, N = X.shape
    chosen = X[np.arange(T), actions]  # (T, N)
    others = np.ones((T, A), dtype=bool)
    others[np.arange(T), actions] = False
    D = (chosen[:, None, :] - X)[others]  # (T * (A - 1), N): chosen minus each other action
    if D.shape[0] > MAX_SEPARATION_ROWS:
        return False
    scale = max(1.0, float(np.max(np.abs(D))))
    D = D / scale
    res = scipy.optimize.linprog(
        np.zeros(N),
        A_ub=np.vstack([-D, -D.sum(axis=0, keepdims=True)]),
        b_ub=np.concatenate([np.zeros(len(D)), [-1.0]]),
        bounds=[(0, None)] * N,
        method="highs",
    )
    return bool(res.status == 0)


def identifiability_problems(
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    eta_free: bool,
    modules: Sequence[str] | None = None,
) -> list[str]:
    """Reasons why the data cannot identify the weights (empty when there are none).

    Parameters
    ----------
    F : numpy.ndarray, shape (T, N, A)
        Unit Q-values.
    actions : numpy.ndarray of int, shape (T,)
        Observed actions.
    mask : numpy.ndarray of bool, shape (T,), optional
        ``False`` for padding steps, which are ignored.
    eta_free : bool
        Whether eta is inferred (then only ``beta = eta * w`` is identified).
    modules : sequence of str, optional
        Module names for the messages.

    Returns
    -------
    list of str
    """
    F = np.asarray(F)
    actions = np.asarray(actions)
    if mask is not None:
        F, actions = F[np.asarray(mask)], actions[np.asarray(mask)]
    T, N, _ = F.shape
    names = list(modules) if modules is not None else [f"module_{n}" for n in range(N)]
    problems = []

    if np.all(actions == actions[0]):
        problems.append(
            f"all {T} observed actions are action {int(actions[0])}: the choices never vary, "
            f"so the data only say which modules favour that action and the weights stay "
            f"close to their prior; record more varied behaviour"
            + (" or fix eta, which otherwise grows without bound" if eta_free else "")
        )

    gram, per_step = _gram_and_spread(F)
    spread = per_step.max(axis=0, initial=0.0)  # (N,): each module's largest
    # a spread that is only round-off of the Q-table computation counts as none, in absolute
    # terms and against the other modules' spreads (the rank test's relative tolerance)
    silent_below = max(_tolerance(F), RANK_RTOL * float(spread.max(initial=0.0)))
    silent = [n for n in range(N) if spread[n] <= silent_below]
    for n in silent:
        problems.append(
            f"module {names[n]!r}: its unit Q-values are the same for every action at every "
            f"step, so the chosen actions carry no information about its weight; "
            + (
                "with eta free its weight is not identified (its posterior is its prior)"
                if eta_free
                else "with eta fixed it is set only by the sum-to-one constraint, as one minus "
                "the other weights"
            )
        )
    for n in range(N):
        informative = int(np.sum(per_step[:, n] > silent_below))
        if n not in silent and informative < RARE_SHARE * T:
            problems.append(
                f"module {names[n]!r} tells the actions apart on only {informative} of {T} "
                f"steps ({100 * informative / T:.1f} %): its weight rests on those steps "
                f"alone, so expect its interval to stay near its prior"
                + (
                    ", and a weight that changes almost no action probability can trade "
                    "with eta; leave the module out or fix eta if it is known"
                    if eta_free
                    else "; leave the module out if its objects are never near"
                )
            )
    null = _null_space(gram)
    if eta_free:
        hidden = null
        extra = null.shape[1] > len(silent)
    else:
        # null vectors d of X with sum(d) = 0: changes of w that keep the simplex and the logits
        sums = np.ones(N) @ null  # (k,), the sum of each orthonormal null vector
        if np.linalg.norm(sums) <= RANK_RTOL:
            hidden = null
        else:  # the null vectors orthogonal to ``sums`` in the null space's coordinates
            hidden = null @ np.linalg.svd(sums[None, :], full_matrices=True)[2][1:].T
        extra = hidden.shape[1] > 0
    if extra:
        involved = [names[n] for n in range(N) if np.max(np.abs(hidden[n]), initial=0.0) > 1e-6]
        problems.append(
            f"the data cannot separate the weights of {', '.join(repr(m) for m in involved)}: "
            f"their unit Q-values are (nearly) linearly dependent across actions, so some "
            f"changes of these weights leave every action probability (almost) unchanged and "
            f"only combinations of them are estimated; drop or merge modules"
        )
    if (
        eta_free
        and T * (F.shape[2] - 1) <= MAX_SEPARATION_ROWS
        and _separable(_centred_design(F), actions)
    ):
        problems.append(
            "the observed actions are separable: some weights make every chosen action at "
            "least as good as all the others, so the likelihood grows without bound as eta "
            "grows and eta's posterior follows its prior's upper tail; fix eta (--eta NUMBER) "
            "or use more data"
        )
    return problems


def gamma_problems(
    gamma_sd: Sequence[float | None],
    modules: Sequence[str],
    low: float,
    high: float,
    *,
    ratio: float = GAMMA_WEAK_RATIO,
) -> list[str]:
    """Modules whose free γ the data barely inform (see the module docstring).

    Parameters
    ----------
    gamma_sd : sequence of float, length N
        Posterior sd (or a point estimate's standard error) of every module's γ; ``None``
        where undefined.
    modules : sequence of str, length N
        Module names.
    low, high : float
        Range of γ's uniform prior.
    ratio : float
        Threshold of posterior sd over prior sd (default :data:`GAMMA_WEAK_RATIO`).

    Returns
    -------
    list of str
        One sentence per weakly identified module (empty when every γ is informed).
    """
    prior_sd = (high - low) / np.sqrt(12.0)
    problems = []
    for name, sd in zip(modules, gamma_sd, strict=True):
        if sd is not None and sd > ratio * prior_sd:
            problems.append(
                f"the discount factor of module {name!r} is weakly identified: its sd "
                f"({sd:.3f}) is {sd / prior_sd:.0%} of the prior's ({prior_sd:.3f}, uniform "
                f"on [{low}, {high}]), so its interval mostly restates the prior; fix it "
                f"(--gamma {name}=VALUE) or record more steps near that module's objects"
            )
    return problems


def warn_identifiability(
    problems: Sequence[str], *, stacklevel: int = 2, what: str = "weights"
) -> None:
    """Issue one :class:`IdentifiabilityWarning` listing ``problems`` (nothing when empty).

    ``what`` names the parameters in the message (``"weights"``, ``"discount factors"``).
    """
    if problems:
        warnings.warn(
            f"{what} not identified: " + "; ".join(problems),
            IdentifiabilityWarning,
            stacklevel=stacklevel + 1,
        )
