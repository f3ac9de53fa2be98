"""The result of a point estimator (:mod:`~bayes_modirl.inference.mle`,
:mod:`~bayes_modirl.inference.paper_ml`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["GAMMA_END", "PointEstimate", "gamma_at_end"]

GAMMA_END: float = 1e-3
"""A γ estimate closer than this fraction of its range to an end gets no standard error."""


def gamma_at_end(gamma: np.ndarray, low: float, high: float) -> np.ndarray:
    """Whether each γ estimate (N,) lies within :data:`GAMMA_END` of an end of its range."""
    gamma = np.asarray(gamma, float)
    return np.minimum(gamma - low, high - gamma) < GAMMA_END * (high - low)


def simplex_tangent_basis(n: int) -> np.ndarray:
    """Orthonormal basis, shape (N, N - 1), of the simplex's tangent space ``{x : sum(x) = 0}``."""
    q, _ = np.linalg.qr(np.eye(n) - 1.0 / n)
    return q[:, : n - 1]


@dataclass(frozen=True)
class PointEstimate:
    """A point estimate of the module weights.

    Attributes
    ----------
    method : str
        ``"mle"``, ``"map"``, ``"paper-ml"`` or ``"paper-rml"``.
    w : numpy.ndarray, shape (N,)
        Estimated weights (summing to one).
    eta : float
        The fixed eta, or its estimate ``sum(beta)`` when it was free.
    beta : numpy.ndarray, shape (N,)
        ``eta * w``, the conditional-logit coefficients.
    eta_free : bool
        Whether eta was estimated.
    n_steps : int
        Number of real (unmasked) steps the estimate used.
    log_likelihood : float
        Log-likelihood at the estimate (the joint, or the factorised one if used).
    converged : bool
        The optimiser reported success and the optimality conditions hold to tolerance.
    message : str
        What the optimiser and the checks said.
    iterations : int
        Optimiser iterations.
    objective : float
        Final value of the minimised objective.
    w_sd, eta_sd : numpy.ndarray of shape (N,), float, or None
        Laplace (inverse observed information) standard errors, where defined.
    action_bias, action_bias_sd : numpy.ndarray of shape (A,) or None
        Estimated intrinsic action preferences (zero-sum) and their Laplace standard errors,
        for a fit with an action bias.
    gamma, gamma_sd : numpy.ndarray of shape (N,) or None
        Estimated discount factors and their Laplace (delta-method) standard errors, for a
        fit with free γ.
    multiplier : float or None
        Lagrange multiplier of ``sum(w) = 1`` (paper estimators).
    details : dict
        Other estimator-specific numbers (e.g. the optimality residual).
    """

    method: str
    w: np.ndarray
    eta: float
    beta: np.ndarray
    eta_free: bool
    n_steps: int
    log_likelihood: float
    converged: bool
    message: str
    iterations: int
    objective: float
    w_sd: np.ndarray | None = None
    eta_sd: float | None = None
    action_bias: np.ndarray | None = None
    action_bias_sd: np.ndarray | None = None
    gamma: np.ndarray | None = None
    gamma_sd: np.ndarray | None = None
    multiplier: float | None = None
    details: dict[str, float] = field(default_factory=dict)
