"""Constrained maximum likelihood (or MAP) of the module weights: the default point estimate.

The constraint is enforced by a bijection, so an unconstrained optimiser can be used:

- eta fixed: ``w = softmax(u_1, ..., u_{N-1}, 0)`` maps ``R^(N-1)`` onto the open simplex;
- eta free: ``beta = exp(u)`` maps ``R^N`` onto the open positive orthant, which is exactly
  the set of ``beta = eta * w`` with ``eta > 0`` and ``w`` on the simplex; the estimate is
  reported as ``beta``, ``eta = sum(beta)`` and ``w = beta / eta``. When every coefficient of
  the unconstrained conditional-logit MLE is positive the two coincide.

The joint softmax log-likelihood is concave in ``beta``, so the maximum over the simplex (eta
fixed) or the orthant (eta free) is global; a weight whose optimum is on the boundary is
approached as ``u_n -> -inf`` and comes out as a small positive number. The objective is
minimised in float64 with SciPy's ``trust-exact`` (exact Hessian from JAX) to a gradient
tolerance far tighter than BFGS's default, and convergence is then decided on the
Karush--Kuhn--Tucker conditions in the natural coordinates: with ``g`` the gradient of the
log posterior, ``w_n |g_n - sum_m w_m g_m|`` must vanish and no zero weight may have
``g_n`` above the others (eta fixed); ``beta_n |g_n|`` must vanish and no ``g_n`` may be
positive (eta free).

With ``alpha > 1`` the Dirichlet log density ``sum_n (alpha_n - 1) log w_n`` is added (MAP).
A free eta gets no prior unless ``priors`` (:class:`Priors`) gives one: the log-normal density
of NUTS's prior is then added; without it the likelihood is maximised. For ``alpha < 1`` the
posterior density is unbounded on the simplex faces, so there is no mode; use a sampler.

Standard errors come from the inverse observed information in the natural coordinates (on
the tangent space of the simplex when eta is fixed), mapped to ``w`` and ``eta`` by the
delta method. They are Laplace approximations, poor for weights near zero.

Intrinsic action preferences
----------------------------
With ``action_bias=True`` the logits get a zero-sum bias per action,
``eta * sum_n w_n F[t, n, a] + b_a`` (see :mod:`bayes_modirl.inference.model`), written as
``b = B c`` with ``B`` (A, A - 1) an orthonormal basis of the zero-sum vectors and ``c`` free
in ``R^(A-1)``. The weights keep their constraint: ``w`` on the simplex (eta fixed) or
``beta = eta * w`` on the positive orthant (eta free), so that the estimator fits the same
model as NUTS and reports weights on the simplex. The log-likelihood stays concave in
``(beta, c)`` (or ``(w, c)``), so the optimum is still global; when every coefficient of the
unconstrained conditional logit with alternative-specific constants is positive, the two
coincide. ``c`` takes no prior (maximum likelihood) unless ``priors`` gives it one, so an
action never observed has no finite optimum (the fit then reports no convergence; NUTS's
prior keeps it finite, and so does :class:`Priors`' ``action_bias_scale``, the same: with
``B`` orthonormal it is a normal of that scale on each coordinate of ``c``). The
KKT residual adds ``max |dL/dc|``; the bias's standard errors are ``sqrt(diag(B cov_c B^T))``
from the joint inverse observed information, so the weights' standard errors account for
the bias being estimated too.

Free discount factors
---------------------
With ``gamma`` (:class:`~bayes_modirl.inference.gamma_splines.FreeGamma`: the splines and
the module states (T, N)), every module's γ is estimated too, on the range of NUTS's uniform prior
(default the spline grid's, [0.5, 0.99]): the unit Q-values are the spline's at γ
(:func:`~bayes_modirl.inference.model.gamma_features`), and γ enters the optimiser through
the bijection ``γ = low + (high - low) * sigmoid(v)``, ``v`` in ``R^N``, appended to the
other coordinates. ``v`` is also γ's natural coordinate: the KKT residual adds
``max |dL/dv|`` (which vanishes also when γ's optimum is at an end of the range, as
``v -> +-inf``), and the Laplace covariance of ``v`` from the joint Hessian is mapped to
γ by the delta method, ``sd(γ) = sd(v) * (γ - low) * (high - γ) / (high - low)``.
The likelihood is not concave in γ, so the optimiser starts from every γ of
``gamma_starts`` (the same for all modules; default 1/6, 1/2 and 5/6 of the way through
the range) and keeps the best optimum. A γ that the data barely inform has a flat profile:
its standard error is large, or undefined when the Hessian is singular; an optimum at an
end of the range (within :data:`~bayes_modirl.inference.point.GAMMA_END` of it) gets none
(NaN), since the Laplace approximation does not hold there (prefer NUTS).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
import scipy.special

from bayes_modirl.errors import InputError
from bayes_modirl.inference._validate import (
    check_action_bias,
    check_alpha,
    check_data,
    check_eta,
)
from bayes_modirl.inference.batch import BatchEstimate, check_batch, float64_chunks, map_chunks
from bayes_modirl.inference.gamma_splines import FreeGamma
from bayes_modirl.inference.likelihood import log_likelihood
from bayes_modirl.inference.model import gamma_features
from bayes_modirl.inference.newton import minimise
from bayes_modirl.inference.nuts import check_gamma_range, state_codes
from bayes_modirl.inference.point import PointEstimate, gamma_at_end, simplex_tangent_basis

GammaArgs = tuple[jax.Array, jax.Array, jax.Array, jax.Array]
"""Knots (G,), spline coefficients (N, G - 1, 4, S, A), and γ's range ``low``, ``high``."""

START_FRACTIONS: tuple[float, ...] = (1 / 6, 1 / 2, 5 / 6)
"""Default starts of a free γ, as fractions of its range (the best optimum is kept)."""

__all__ = ["Priors", "fit_mle", "fit_mle_batch"]


@dataclasses.dataclass(frozen=True)
class Priors:
    """Priors that make :func:`fit_mle` a posterior mode, NUTS's by default where set.

    Attributes
    ----------
    eta : (float, float), optional
        ``(mu, sigma)`` of a log-normal prior on a free η (NUTS's is
        :data:`~bayes_modirl.inference.model.ETA_PRIOR`); ``None``: none. Where the
        likelihood grows without end as η does (a few steps in which one module's best
        action is taken wherever it has one), it keeps η finite.
    action_bias_scale : float, optional
        Scale of a zero-sum normal prior on the action bias (NUTS's is 1 nat); ``None``:
        none (an action never taken then has no finite optimum).
    """

    eta: tuple[float, float] | None = None
    action_bias_scale: float | None = None

    def vector(self, eta_free: bool) -> np.ndarray:
        """``(mu, 1 / sigma^2, 1 / s^2)``, shape (3,), as :class:`_Data` holds them (a
        precision of 0 is no prior; η's is 0 when η is fixed)."""
        mu, sigma = (0.0, math.inf) if self.eta is None or not eta_free else self.eta
        scale = math.inf if self.action_bias_scale is None else self.action_bias_scale
        if not (sigma > 0 and scale > 0):
            raise InputError("a prior's scale (eta's sigma, action_bias_scale) must be > 0")
        return np.array([float(mu), 1.0 / float(sigma) ** 2, 1.0 / float(scale) ** 2])


class _Data(NamedTuple):
    """One data set and the fixed parts of the objective of its fit.

    Attributes
    ----------
    F : jax.Array, shape (T, N, A)
        Unit Q-values, or with ``gamma`` the module state codes (as numbers).
    actions, mask : jax.Array, shapes (T,) and (T,)
        Observed actions and real (``True``) or padding steps.
    eta : jax.Array, shape ()
        The fixed eta, or 1 when eta is free (the weights are then ``beta``).
    alpha : jax.Array, shape (N,)
        Dirichlet concentration.
    basis : jax.Array, shape (A, A - 1), optional
        Basis of the zero-sum action bias ``b = B c``, when it is fitted.
    gamma : GammaArgs, optional
        The splines and range of a free γ.
    prior : jax.Array, shape (3,), optional
        ``(mu, 1 / sigma^2, 1 / s^2)``: a free η's log-normal prior (mu, sigma) and the
        action bias's normal prior of scale ``s`` (see :func:`fit_mle`); a precision of 0
        is no prior.
    """

    F: jax.Array
    actions: jax.Array
    mask: jax.Array
    eta: jax.Array
    alpha: jax.Array
    basis: jax.Array | None = None
    gamma: GammaArgs | None = None
    prior: jax.Array | None = None


def _unpack(
    theta: jax.Array, F: jax.Array, basis: jax.Array | None, gamma: GammaArgs | None
) -> tuple[jax.Array, jax.Array | None, jax.Array]:
    """Split natural coordinates into the weight part (N,), the action bias ``B c`` (A,) or
    None, and the features (T, N, A): ``F`` itself, or with ``gamma`` the spline's Q-values
    of the state codes in ``F`` at ``γ(v)``, ``v`` being the last N coordinates."""
    n = F.shape[1]
    w_part = theta[:n]
    k = theta.size - (0 if gamma is None else n)
    bias = None if basis is None else basis @ theta[n:k]
    if gamma is not None:
        F = gamma_features(F, gamma[:2], _gamma_of(theta[k:], gamma), rows_last=False)
    return w_part, bias, F


def _gamma_of(v: jax.Array, gamma: GammaArgs) -> jax.Array:
    """γ (N,) in ``(low, high)`` from its unconstrained coordinates ``v`` (N,)."""
    low, high = gamma[2], gamma[3]
    return low + (high - low) * jax.nn.sigmoid(v)


def _log_posterior_natural(
    theta: jax.Array, data: _Data, *, eta_free: bool, factorised: bool
) -> jax.Array:
    """Log likelihood plus Dirichlet log density (up to a constant) of ``theta``.

    ``theta`` is ``beta`` (N,) when eta is free, else ``w`` (N,); with an action bias
    (``data.basis`` given), followed by the bias coordinates ``c`` (A - 1,); with a free γ
    (``data.gamma`` given), followed by γ's unconstrained coordinates ``v`` (N,).
    """
    F, actions, mask, eta, alpha, basis, gamma, prior = data
    w_part, bias, F = _unpack(theta, F, basis, gamma)
    flat = alpha == 1.0  # no prior term, so zero weights stay finite and differentiable
    safe = jnp.where(flat, 1.0, w_part)
    if eta_free:
        ll = log_likelihood(F, actions, w_part, 1.0, mask=mask, factorised=factorised, bias=bias)
        log_w = jnp.log(safe) - jnp.log(jnp.sum(w_part))
    else:
        ll = log_likelihood(F, actions, w_part, eta, mask=mask, factorised=factorised, bias=bias)
        log_w = jnp.log(safe)
    lp = ll + jnp.sum(jnp.where(flat, 0.0, (alpha - 1.0) * log_w))
    if prior is None:
        return lp
    mu, eta_precision, bias_precision = prior[0], prior[1], prior[2]
    if eta_free:  # the log-normal density of eta = sum(beta)
        log_eta = jnp.log(jnp.sum(w_part))
        lp += jnp.where(eta_precision > 0, -log_eta - 0.5 * eta_precision * (log_eta - mu) ** 2, 0)
    if basis is not None:  # b = B c with B orthonormal: a zero-sum normal b is a normal c
        n = w_part.shape[0]
        c = theta[n : n + basis.shape[1]]
        lp -= 0.5 * bias_precision * jnp.sum(c**2)
    return lp


def _from_unconstrained(u: jax.Array, eta_free: bool, n: int) -> jax.Array:
    """Natural coordinates from the optimiser's: weights (N,) then any bias coordinates and
    γ coordinates (which are the same in both)."""
    k = n if eta_free else n - 1
    u_w, rest = u[:k], u[k:]
    if eta_free:
        return jnp.concatenate([jnp.exp(u_w), rest])
    return jnp.concatenate([jax.nn.softmax(jnp.concatenate([u_w, jnp.zeros(1, u.dtype)])), rest])


def _negative_log_posterior(
    u: jax.Array, data: _Data, *, eta_free: bool, factorised: bool
) -> jax.Array:
    theta = _from_unconstrained(u, eta_free, data.F.shape[1])
    return -_log_posterior_natural(theta, data, eta_free=eta_free, factorised=factorised)


_STATIC = ("eta_free", "factorised")
_value_and_grad = jax.jit(jax.value_and_grad(_negative_log_posterior), static_argnames=_STATIC)
_hessian = jax.jit(jax.hessian(_negative_log_posterior), static_argnames=_STATIC)


def _optimality(
    theta: jax.Array, data: _Data, *, eta_free: bool, factorised: bool
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The optimality report of an estimate ``theta`` (``beta`` when eta is free, else ``w``,
    then the bias coordinates when ``data.basis`` is given, then γ's coordinates ``v`` when
    ``data.gamma`` is given).

    Returns the Hessian (K, K) of the log posterior in ``theta``, the log-likelihood and the
    KKT residual (see the module docstring), for one data set.
    """
    static = {"eta_free": eta_free, "factorised": factorised}
    grad = jax.grad(_log_posterior_natural)(theta, data, **static)
    hess = jax.hessian(_log_posterior_natural)(theta, data, **static)
    n = data.F.shape[1]
    w_part, bias, features = _unpack(theta, data.F, data.basis, data.gamma)
    g_w = grad[:n]
    ll = log_likelihood(
        features,
        data.actions,
        w_part,
        1.0 if eta_free else data.eta,
        mask=data.mask,
        factorised=factorised,
        bias=bias,
    )
    excess = g_w if eta_free else g_w - w_part @ g_w
    kkt = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(w_part * excess)), jnp.max(excess)), 0.0)
    if theta.size > n:  # the bias and γ coordinates are free: their gradient must vanish
        kkt = jnp.maximum(kkt, jnp.max(jnp.abs(grad[n:])))
    return hess, ll, kkt


_optimality_jit = jax.jit(_optimality, static_argnames=_STATIC)


def _check_prior(
    alpha: float | Sequence[float], eta: float | None, n: int
) -> tuple[np.ndarray, float | None]:
    """The Dirichlet concentration (N,) and the fixed eta (``None`` when free), checked."""
    alpha_vec = check_alpha(alpha, n)
    if np.any(alpha_vec < 1):
        raise InputError(
            "a point estimate needs alpha >= 1: for alpha < 1 the Dirichlet density is "
            "unbounded on the simplex faces and the posterior has no mode; use a sampler"
        )
    return alpha_vec, check_eta(eta)


def _natural_estimates(
    theta: np.ndarray, eta: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``w``, ``eta`` and ``beta`` from the weight part ``theta`` of shape (..., N)."""
    if eta is None:
        eta_hat = theta.sum(axis=-1)
        return theta / eta_hat[..., None], eta_hat, theta
    return theta, np.full(theta.shape[:-1], float(eta)), eta * theta


def _laplace_sd(
    hess: np.ndarray,
    theta: np.ndarray,
    eta_free: bool,
    bias_basis: np.ndarray | None = None,
    gamma_range: tuple[float, float] | None = None,
) -> tuple[np.ndarray | None, float | None, np.ndarray | None, np.ndarray | None]:
    """Delta-method standard errors of ``w``, eta, the action bias and γ from the Hessian.

    ``theta`` (K,) and ``hess`` (K, K) are in natural coordinates: the N weight coordinates,
    then, with ``bias_basis`` (A, A - 1), the bias coordinates ``c`` (``b = B c``), then,
    with ``gamma_range`` ``(low, high)``, γ's unconstrained coordinates ``v`` (N,). Returns
    ``(w_sd (N,), eta_sd or None, bias_sd (A,) or None, gamma_sd (N,) or None)``, all
    ``None`` where undefined.
    """
    k = theta.size
    n_bias = 0 if bias_basis is None else bias_basis.shape[1]
    n = (k - n_bias) // (1 if gamma_range is None else 2)
    w_part = theta[:n]
    try:
        if eta_free:
            cov = np.linalg.inv(-hess)
        else:  # on the simplex's tangent space in the weights; the other coordinates are free
            tangent = np.zeros((k, k - 1))
            tangent[:n, : n - 1] = simplex_tangent_basis(n)
            tangent[n:, n - 1 :] = np.eye(k - n)
            cov = tangent @ np.linalg.inv(-(tangent.T @ hess @ tangent)) @ tangent.T
    except np.linalg.LinAlgError:
        return None, None, None, None
    var_eta = None
    if eta_free:
        eta = w_part.sum()
        jac = (np.eye(n) - np.outer(w_part / eta, np.ones(n))) / eta
        cov_w = jac @ cov[:n, :n] @ jac.T
        var_eta = float(np.ones(n) @ cov[:n, :n] @ np.ones(n))
    else:
        cov_w = cov[:n, :n]
    var_w = np.diag(cov_w)
    bias = slice(n, n + n_bias)
    var_b = None if bias_basis is None else np.diag(bias_basis @ cov[bias, bias] @ bias_basis.T)
    var_g = None
    if gamma_range is not None:
        low, high = gamma_range
        gamma = low + (high - low) * scipy.special.expit(theta[n + n_bias :])
        slope = (gamma - low) * (high - gamma) / (high - low)  # dγ/dv
        var_g = np.diag(cov)[n + n_bias :] * slope**2
    checked = [var_w] + [v for v in (var_eta, var_b, var_g) if v is not None]
    if not all(np.all(np.isfinite(v)) and np.all(np.asarray(v) >= 0) for v in checked):
        return None, None, None, None
    return (
        np.sqrt(var_w),
        None if var_eta is None else float(np.sqrt(var_eta)),
        None if var_b is None else np.sqrt(var_b),
        None if var_g is None else np.sqrt(var_g),
    )


def fit_mle(
    F: np.ndarray | None,
    actions: np.ndarray,
    *,
    eta: float | None = None,
    alpha: float | Sequence[float] = 1.0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
    action_bias: bool = False,
    gamma: FreeGamma | None = None,
    gamma_starts: Sequence[float] | None = None,
    gtol: float = 1e-9,
    max_iter: int = 1000,
    priors: Priors | None = None,
) -> PointEstimate:
    """Maximum likelihood (``alpha = 1``) or MAP (``alpha > 1``, or a prior on η or the
    action bias) weights on the simplex.

    Parameters
    ----------
    F : array_like, shape (T, N, A), or None
        Unit Q-values; ``None`` with ``gamma`` (then its states give the data).
    actions : array_like of int, shape (T,)
        Observed actions.
    eta : float, optional
        Fixed inverse temperature; ``None`` (default) estimates it jointly, i.e. estimates
        ``beta = eta * w`` on the positive orthant.
    alpha : float or sequence of float, default 1.0
        Dirichlet concentration; 1 gives the MLE, values above 1 the MAP estimate.
    mask : array_like of bool, shape (T,), optional
        ``False`` for padding steps.
    factorised : bool, default False
        Maximise the paper's factorised likelihood (Eq. 14) instead of the joint one.
    action_bias : bool, default False
        Estimate intrinsic action preferences too (zero-sum, see the module docstring).
    gamma : FreeGamma, optional
        Estimate every module's discount factor too, on the range of ``gamma`` (default the
        spline grid's, NUTS's prior range), with the Q-tables as splines in γ and the module
        states of every step (:class:`~bayes_modirl.inference.gamma_splines.FreeGamma`; see
        the module docstring).
    gamma_starts : sequence of float, optional
        Starting γ of the optimiser (each the same for every module; the best optimum is
        kept). Default: the points 1/6, 1/2 and 5/6 of the way through the range.
    gtol : float, default 1e-9
        Gradient tolerance of the optimiser, relative to the number of real steps.
    max_iter : int, default 1000
        Iteration limit of the optimiser (per start).
    priors : Priors, optional
        Priors on a free η and on the action bias (default none: maximum likelihood).

    Returns
    -------
    PointEstimate
        ``method`` is ``"mle"`` or ``"map"``; ``details`` holds ``kkt_residual``;
        ``action_bias`` and ``action_bias_sd`` (A,) are set with ``action_bias``, ``gamma``
        and ``gamma_sd`` (N,) with ``gamma`` (``gamma_sd`` NaN for a γ at an end of
        its range), and then ``details`` also holds ``gamma_low`` and ``gamma_high``.

    Raises
    ------
    InputError
        If some ``alpha < 1`` (no posterior mode exists), for an action bias with the
        factorised likelihood, for ``gamma`` with ``F``, or for a γ range or start outside
        the spline grid.
    """
    gamma_bounds = None
    if gamma is not None:
        if F is not None:
            raise InputError("with free gamma give the module states (states=), not F")
        F = state_codes(gamma.tables, gamma.states)
        gamma_bounds = check_gamma_range(gamma.tables, gamma.range)
    F, actions, mask = check_data(F, actions, mask)
    n = F.shape[1]
    alpha_vec, eta = _check_prior(alpha, eta, n)
    with_bias = check_action_bias(action_bias, 1.0, factorised) is not None
    bias_basis = simplex_tangent_basis(F.shape[2]) if with_bias else None
    n_bias = 0 if bias_basis is None else bias_basis.shape[1]
    eta_free = eta is None
    static = {"eta_free": eta_free, "factorised": bool(factorised)}
    n_real = int(mask.sum())
    v_starts = [np.zeros(0)]
    if gamma_bounds is not None:
        v_starts = [np.full(n, v) for v in _gamma_start_coordinates(gamma_bounds, gamma_starts)]

    with jax.enable_x64(True):
        gamma_arrays = None
        if gamma_bounds is not None:
            gamma_arrays = (*gamma.tables.spline_arrays(), *gamma_bounds)

        def f64(x: Any) -> jax.Array | None:
            return None if x is None else jnp.asarray(x, jnp.float64)

        prior = (priors or Priors()).vector(eta_free)
        data = _Data(
            f64(F),
            jnp.asarray(actions),
            jnp.asarray(mask),
            f64(1.0 if eta_free else eta),
            f64(alpha_vec),
            f64(bias_basis),
            None if gamma_arrays is None else tuple(f64(x) for x in gamma_arrays),
            f64(prior),
        )
        u_w = np.full(n, -np.log(n)) if eta_free else np.zeros(n - 1)
        starts = [np.concatenate([u_w, np.zeros(n_bias), v0]) for v0 in v_starts]
        res = _best_of(starts, data, static, gtol * max(n_real, 1), max_iter)
        theta_j = _from_unconstrained(jnp.asarray(res.x), eta_free, n)
        hess_nat, ll, kkt = (np.asarray(x) for x in _optimality_jit(theta_j, data, **static))
        gamma_hat = (
            None if gamma_bounds is None else np.asarray(_gamma_of(theta_j[-n:], data.gamma))
        )
    est = _estimate(
        res, np.asarray(theta_j), hess_nat, float(ll), float(kkt), gamma_hat, gamma_bounds,
        eta=eta, alpha=alpha_vec, bias_basis=bias_basis, n_real=n_real,
    )  # fmt: skip
    # a posterior mode where a prior applies: η's when η is free, the bias's when fitted
    with_prior = prior[1] > 0 or (with_bias and prior[2] > 0)
    return dataclasses.replace(est, method="map") if with_prior else est


def _estimate(
    res: scipy.optimize.OptimizeResult,
    theta: np.ndarray,
    hess_nat: np.ndarray,
    ll: float,
    kkt: float,
    gamma_hat: np.ndarray | None,
    gamma_bounds: tuple[float, float] | None,
    *,
    eta: float | None,
    alpha: np.ndarray,
    bias_basis: np.ndarray | None,
    n_real: int,
) -> PointEstimate:
    """The :class:`PointEstimate` at the optimum ``theta`` (natural coordinates) with its
    Laplace standard errors from the Hessian there; converged by the KKT residual."""
    n = len(alpha)
    eta_free = eta is None
    n_bias = 0 if bias_basis is None else bias_basis.shape[1]
    w, eta_hat, beta = _natural_estimates(theta[:n], eta)
    # The KKT conditions decide: near the optimum trust-exact may stop with a "cannot
    # improve" status because the objective no longer changes in float64.
    kkt_tol = 1e-6 * max(n_real, 1)
    message = f"{res.message}; KKT residual {kkt:.3g} (tolerance {kkt_tol:.3g})"
    w_sd, eta_sd, bias_sd, gamma_sd = _laplace_sd(
        hess_nat, theta, eta_free, bias_basis, gamma_bounds
    )
    details = {"kkt_residual": kkt}
    if gamma_bounds is not None:
        low, high = gamma_bounds
        details |= {"gamma_low": low, "gamma_high": high}
        if gamma_sd is not None:  # no Laplace approximation at an end of the range
            gamma_sd = np.where(gamma_at_end(gamma_hat, low, high), np.nan, gamma_sd)
    return PointEstimate(
        method="mle" if np.all(alpha == 1) else "map",
        w=w,
        eta=float(eta_hat),
        beta=beta,
        eta_free=eta_free,
        n_steps=n_real,
        log_likelihood=ll,
        converged=bool(kkt <= kkt_tol),
        message=message,
        iterations=int(res.nit),
        objective=float(res.fun),
        w_sd=w_sd,
        eta_sd=eta_sd,
        action_bias=None if bias_basis is None else bias_basis @ theta[n : n + n_bias],
        action_bias_sd=bias_sd,
        gamma=gamma_hat,
        gamma_sd=gamma_sd,
        details=details,
    )


def _best_of(
    starts: list[np.ndarray], data: _Data, static: dict, gtol: float, max_iter: int
) -> scipy.optimize.OptimizeResult:
    """The lowest of SciPy's trust-exact minima of the negative log posterior from each
    start (unconstrained coordinates); with nothing to estimate, the start itself."""

    def fun(u: np.ndarray) -> tuple[float, np.ndarray]:
        value, grad = _value_and_grad(jnp.asarray(u), data, **static)
        return float(value), np.asarray(grad)

    def hess(u: np.ndarray) -> np.ndarray:
        return np.asarray(_hessian(jnp.asarray(u), data, **static))

    res = None
    for u0 in starts:
        if u0.size == 0:  # one module, eta fixed: nothing to estimate
            found = scipy.optimize.OptimizeResult(
                x=u0, success=True, message="nothing to fit", nit=0
            )
            found.fun = fun(u0)[0]
        else:
            found = scipy.optimize.minimize(
                fun,
                u0,
                jac=True,
                hess=hess,
                method="trust-exact",
                options={"gtol": gtol, "maxiter": max_iter},
            )
        if res is None or found.fun < res.fun:
            res = found
    return res


def _gamma_start_coordinates(
    bounds: tuple[float, float], starts: Sequence[float] | None
) -> list[float]:
    """Unconstrained coordinates ``v`` of the starting γ (see :func:`fit_mle`)."""
    low, high = bounds
    if starts is None:
        starts = [low + (high - low) * q for q in START_FRACTIONS]
    starts = [float(g) for g in starts]
    if not starts or not all(low < g < high for g in starts):
        raise InputError(f"gamma_starts must lie inside ({low}, {high}), got {starts}")
    return [float(scipy.special.logit((g - low) / (high - low))) for g in starts]


# --------------------------------------------------------------------------- many data sets


@partial(jax.jit, static_argnames=(*_STATIC, "max_iter"))
def _fit_chunk(
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    alpha: jax.Array,
    gtol: jax.Array,
    *,
    eta_free: bool,
    factorised: bool,
    max_iter: int,
) -> tuple[jax.Array, ...]:
    """Newton fits and their optimality report for a chunk of data sets (leading axis)."""
    static = {"eta_free": eta_free, "factorised": factorised}
    n = F.shape[-2]
    theta0 = jnp.full(n, 1.0 / n, F.dtype)

    def one(F: jax.Array, actions: jax.Array, mask: jax.Array) -> tuple[jax.Array, ...]:
        data = _Data(F, actions, mask, eta, alpha)

        def objective(theta: jax.Array) -> jax.Array:
            return -_log_posterior_natural(theta, data, **static)

        tol = gtol * jnp.maximum(jnp.sum(mask), 1)
        domain = "orthant" if eta_free else "simplex"
        theta, _, _, it = minimise(objective, theta0, tol, domain=domain, max_iter=max_iter)
        hess, ll, kkt = _optimality(theta, data, **static)
        return theta, hess, ll, kkt, it

    return jax.vmap(one)(F, actions, mask)


def fit_mle_batch(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float | None = None,
    alpha: float | Sequence[float] = 1.0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
    gtol: float = 1e-9,
    max_iter: int = 100,
    chunk: int = 1024,
    progress: bool | None = None,
) -> BatchEstimate:
    """:func:`fit_mle` for B data sets at once, by an active-set Newton method compiled once
    (:func:`~bayes_modirl.inference.newton.minimise`).

    The optimisation runs in JAX, :func:`jax.vmap`-ed over the data sets, in float64, on
    the objective of :func:`fit_mle`, with its convergence test (the KKT residual at most
    1e-6 per real step). It works in the natural coordinates, where the problem is concave,
    so a weight whose optimum is on the simplex boundary comes out as exactly 0 (the
    bijection of :func:`fit_mle` leaves it at about 1e-8); otherwise both find the same
    optimum to within the tolerance. Stopping: KKT residual at most ``gtol`` per real step.

    Parameters
    ----------
    F, actions : array_like, shapes (B, T, N, A) and (B, T)
        Unit Q-values and observed actions of every data set (as
        :func:`~bayes_modirl.inference.batch.check_batch` takes them).
    eta, alpha, factorised, gtol
        As for :func:`fit_mle` (the same for every data set).
    mask : array_like of bool, shape (B, T), optional
        ``False`` for padding steps (data sets of different lengths).
    max_iter : int, default 100
        Newton iterations at most.
    chunk, progress : int (default 1024), bool (optional)
        Data sets per compiled call, and a progress bar (as for
        :func:`~bayes_modirl.inference.batch.map_chunks`).

    Returns
    -------
    BatchEstimate
        ``w`` (B, N), ``eta`` (B,), ``converged`` (B,), ``w_sd`` (B, N) (NaN where the
        Laplace approximation is undefined); ``details`` holds ``beta`` (B, N),
        ``log_likelihood``, ``kkt_residual`` and ``iterations`` (B,), and ``eta_sd`` (B,)
        when eta is free.
    """
    start = time.perf_counter()
    F, actions, mask = check_batch(F, actions, mask)
    n = F.shape[2]
    alpha_vec, eta = _check_prior(alpha, eta, n)
    eta_free = eta is None
    static = {"eta_free": eta_free, "factorised": bool(factorised), "max_iter": int(max_iter)}

    run = float64_chunks(_fit_chunk, 1.0 if eta_free else eta, alpha_vec, float(gtol), **static)
    theta, hess, ll, kkt, it = map_chunks(
        run, (F, actions, mask), chunk=chunk, progress=progress, desc="MLE fits"
    )
    n_real = mask.sum(axis=1)
    w, eta_hat, beta = _natural_estimates(theta, eta)
    sds = [_laplace_sd(hess[b], theta[b], eta_free)[:2] for b in range(len(theta))]
    w_sd = np.array([np.full(n, np.nan) if s is None else s for s, _ in sds])
    details = {
        "beta": beta,
        "log_likelihood": ll,
        "kkt_residual": kkt,
        "iterations": it,
    }
    if eta_free:
        details["eta_sd"] = np.array([np.nan if e is None else e for _, e in sds])
    return BatchEstimate(
        method="mle" if np.all(alpha_vec == 1) else "map",
        w=w,
        eta=eta_hat,
        converged=kkt <= 1e-6 * np.maximum(n_real, 1),
        seconds=time.perf_counter() - start,
        w_sd=w_sd,
        details=details,
    )
