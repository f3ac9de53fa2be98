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
A free eta gets no prior here (it maximises the likelihood). For ``alpha < 1`` the posterior
density is unbounded on the simplex faces, so there is no mode; use a sampler.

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
coincide. ``c`` takes no prior (maximum likelihood), so an action never observed has no
finite optimum (the fit then reports no convergence; NUTS's prior keeps it finite). The
KKT residual adds ``max |dL/dc|``; the bias's standard errors are ``sqrt(diag(B cov_c B^T))``
from the joint inverse observed information, so the weights' standard errors account for
the bias being estimated too.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from bayes_modirl.errors import InputError
from bayes_modirl.inference._validate import (
    check_action_bias,
    check_alpha,
    check_data,
    check_eta,
)
from bayes_modirl.inference.batch import BatchEstimate, check_batch, map_chunks
from bayes_modirl.inference.likelihood import log_likelihood
from bayes_modirl.inference.newton import minimise
from bayes_modirl.inference.point import PointEstimate, simplex_tangent_basis

__all__ = ["fit_mle", "fit_mle_batch"]


def _log_posterior_natural(
    theta: jax.Array,
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    alpha: jax.Array,
    basis: jax.Array | None = None,
    *,
    eta_free: bool,
    factorised: bool,
) -> jax.Array:
    """Log likelihood plus Dirichlet log density (up to a constant) of ``theta``.

    ``theta`` is ``beta`` (N,) when eta is free, else ``w`` (N,); with an action bias
    (``basis`` (A, A - 1) given), followed by the bias coordinates ``c`` (A - 1,).
    """
    n = F.shape[1]
    theta, bias = _split(theta, n, basis)
    flat = alpha == 1.0  # no prior term, so zero weights stay finite and differentiable
    safe = jnp.where(flat, 1.0, theta)
    if eta_free:
        ll = log_likelihood(F, actions, theta, 1.0, mask=mask, factorised=factorised, bias=bias)
        log_w = jnp.log(safe) - jnp.log(jnp.sum(theta))
    else:
        ll = log_likelihood(F, actions, theta, eta, mask=mask, factorised=factorised, bias=bias)
        log_w = jnp.log(safe)
    return ll + jnp.sum(jnp.where(flat, 0.0, (alpha - 1.0) * log_w))


def _split(theta: jax.Array, n: int, basis: jax.Array | None) -> tuple[jax.Array, jax.Array | None]:
    """The weight part (N,) of natural coordinates and the action bias ``B c`` (A,) or None."""
    if basis is None:
        return theta, None
    return theta[:n], basis @ theta[n:]


def _from_unconstrained(u: jax.Array, eta_free: bool, n: int) -> jax.Array:
    """Natural coordinates from the optimiser's: weights (N,) then any bias coordinates."""
    k = n if eta_free else n - 1
    u_w, c = u[:k], u[k:]
    if eta_free:
        return jnp.concatenate([jnp.exp(u_w), c])
    return jnp.concatenate([jax.nn.softmax(jnp.concatenate([u_w, jnp.zeros(1, u.dtype)])), c])


def _negative_log_posterior(u: jax.Array, *args: jax.Array, eta_free: bool, factorised: bool):
    theta = _from_unconstrained(u, eta_free, args[0].shape[1])
    return -_log_posterior_natural(theta, *args, eta_free=eta_free, factorised=factorised)


_STATIC = ("eta_free", "factorised")
_value_and_grad = jax.jit(jax.value_and_grad(_negative_log_posterior), static_argnames=_STATIC)
_hessian = jax.jit(jax.hessian(_negative_log_posterior), static_argnames=_STATIC)


def _optimality(
    theta: jax.Array,
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    alpha: jax.Array,
    basis: jax.Array | None = None,
    *,
    eta_free: bool,
    factorised: bool,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The optimality report of an estimate ``theta`` (``beta`` when eta is free, else ``w``,
    then the bias coordinates when ``basis`` is given).

    Returns the Hessian (K, K) of the log posterior in ``theta``, the log-likelihood and the
    KKT residual (see the module docstring), for one data set.
    """
    args = (F, actions, mask, eta, alpha, basis)
    static = {"eta_free": eta_free, "factorised": factorised}
    grad = jax.grad(_log_posterior_natural)(theta, *args, **static)
    hess = jax.hessian(_log_posterior_natural)(theta, *args, **static)
    n = F.shape[1]
    w_part, bias = _split(theta, n, basis)
    g_w = grad[:n]
    ll = log_likelihood(
        F, actions, w_part, 1.0 if eta_free else eta, mask=mask, factorised=factorised, bias=bias
    )
    excess = g_w if eta_free else g_w - w_part @ g_w
    kkt = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(w_part * excess)), jnp.max(excess)), 0.0)
    if basis is not None:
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
    hess: np.ndarray, theta: np.ndarray, eta_free: bool, bias_basis: np.ndarray | None = None
) -> tuple[np.ndarray | None, float | None, np.ndarray | None]:
    """Delta-method standard errors of ``w``, eta and the action bias from the Hessian.

    ``theta`` (K,) and ``hess`` (K, K) are in natural coordinates: the N weight coordinates,
    then, with ``bias_basis`` (A, A - 1), the bias coordinates ``c`` (``b = B c``). Returns
    ``(w_sd (N,), eta_sd or None, bias_sd (A,) or None)``, all ``None`` where undefined.
    """
    k = theta.size
    n = k if bias_basis is None else k - bias_basis.shape[1]
    w_part = theta[:n]
    try:
        if eta_free:
            cov = np.linalg.inv(-hess)
        else:  # on the simplex's tangent space in the weights; the bias is free
            tangent = np.zeros((k, k - 1))
            tangent[:n, : n - 1] = simplex_tangent_basis(n)
            tangent[n:, n - 1 :] = np.eye(k - n)
            cov = tangent @ np.linalg.inv(-(tangent.T @ hess @ tangent)) @ tangent.T
    except np.linalg.LinAlgError:
        return None, None, None
    var_eta = None
    if eta_free:
        eta = w_part.sum()
        jac = (np.eye(n) - np.outer(w_part / eta, np.ones(n))) / eta
        cov_w = jac @ cov[:n, :n] @ jac.T
        var_eta = float(np.ones(n) @ cov[:n, :n] @ np.ones(n))
    else:
        cov_w = cov[:n, :n]
    var_w = np.diag(cov_w)
    var_b = None if bias_basis is None else np.diag(bias_basis @ cov[n:, n:] @ bias_basis.T)
    checked = [var_w] + [v for v in (var_eta, var_b) if v is not None]
    if not all(np.all(np.isfinite(v)) and np.all(np.asarray(v) >= 0) for v in checked):
        return None, None, None
    return (
        np.sqrt(var_w),
        None if var_eta is None else float(np.sqrt(var_eta)),
        None if var_b is None else np.sqrt(var_b),
    )


def fit_mle(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float | None = None,
    alpha: float | Sequence[float] = 1.0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
    action_bias: bool = False,
    gtol: float = 1e-9,
    max_iter: int = 1000,
) -> PointEstimate:
    """Maximum likelihood (``alpha = 1``) or MAP (``alpha > 1``) weights on the simplex.

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values.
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
    gtol : float, default 1e-9
        Gradient tolerance of the optimiser, relative to the number of real steps.
    max_iter : int, default 1000
        Iteration limit of the optimiser.

    Returns
    -------
    PointEstimate
        ``method`` is ``"mle"`` or ``"map"``; ``details`` holds ``kkt_residual``;
        ``action_bias`` and ``action_bias_sd`` (A,) are set with ``action_bias``.

    Raises
    ------
    InputError
        If some ``alpha < 1`` (no posterior mode exists), or for an action bias with the
        factorised likelihood.
    """
    F, actions, mask = check_data(F, actions, mask)
    n = F.shape[1]
    alpha_vec, eta = _check_prior(alpha, eta, n)
    with_bias = check_action_bias(action_bias, 1.0, factorised) is not None
    bias_basis = simplex_tangent_basis(F.shape[2]) if with_bias else None
    eta_free = eta is None
    static = {"eta_free": eta_free, "factorised": bool(factorised)}
    n_real = int(mask.sum())

    with jax.enable_x64(True):
        args = (
            jnp.asarray(F, jnp.float64),
            jnp.asarray(actions),
            jnp.asarray(mask),
            jnp.asarray(1.0 if eta_free else eta, jnp.float64),
            jnp.asarray(alpha_vec, jnp.float64),
            None if bias_basis is None else jnp.asarray(bias_basis, jnp.float64),
        )

        def fun(u: np.ndarray) -> tuple[float, np.ndarray]:
            value, grad = _value_and_grad(jnp.asarray(u), *args, **static)
            return float(value), np.asarray(grad)

        def hess(u: np.ndarray) -> np.ndarray:
            return np.asarray(_hessian(jnp.asarray(u), *args, **static))

        u0 = np.full(n, -np.log(n)) if eta_free else np.zeros(n - 1)
        if bias_basis is not None:
            u0 = np.concatenate([u0, np.zeros(bias_basis.shape[1])])
        if u0.size == 0:  # one module, eta fixed: nothing to estimate
            res = scipy.optimize.OptimizeResult(x=u0, success=True, message="nothing to fit", nit=0)
            res.fun = fun(u0)[0]
        else:
            res = scipy.optimize.minimize(
                fun,
                u0,
                jac=True,
                hess=hess,
                method="trust-exact",
                options={"gtol": gtol * max(n_real, 1), "maxiter": max_iter},
            )
        theta_j = _from_unconstrained(jnp.asarray(res.x), eta_free, n)
        theta = np.asarray(theta_j)
        hess_nat, ll, kkt = (np.asarray(x) for x in _optimality_jit(theta_j, *args, **static))
    w, eta_hat, beta = _natural_estimates(theta[:n], eta)
    ll, kkt = float(ll), float(kkt)

    # The KKT conditions decide: near the optimum trust-exact may stop with a "cannot
    # improve" status because the objective no longer changes in float64.
    kkt_tol = 1e-6 * max(n_real, 1)
    converged = bool(kkt <= kkt_tol)
    message = f"{res.message}; KKT residual {kkt:.3g} (tolerance {kkt_tol:.3g})"
    w_sd, eta_sd, bias_sd = _laplace_sd(hess_nat, theta, eta_free, bias_basis)
    return PointEstimate(
        method="mle" if np.all(alpha_vec == 1) else "map",
        w=w,
        eta=float(eta_hat),
        beta=beta,
        eta_free=eta_free,
        n_steps=n_real,
        log_likelihood=ll,
        converged=converged,
        message=message,
        iterations=int(res.nit),
        objective=float(res.fun),
        w_sd=w_sd,
        eta_sd=eta_sd,
        action_bias=None if bias_basis is None else bias_basis @ theta[n:],
        action_bias_sd=bias_sd,
        details={"kkt_residual": kkt},
    )


# --------------------------------------------------------------------------- many data sets


@partial(jax.jit, static_argnames=(*_STATIC, "max_iter"))
def _fit_chunk(
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    alpha: jax.Array,
    gtol: float,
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
        def objective(theta: jax.Array) -> jax.Array:
            return -_log_posterior_natural(theta, F, actions, mask, eta, alpha, **static)

        tol = gtol * jnp.maximum(jnp.sum(mask), 1)
        domain = "orthant" if eta_free else "simplex"
        theta, _, _, it = minimise(objective, theta0, tol, domain=domain, max_iter=max_iter)
        hess, ll, kkt = _optimality(theta, F, actions, mask, eta, alpha, **static)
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
    F : array_like, shape (B, T, N, A)
        Unit Q-values of each data set.
    actions : array_like of int, shape (B, T)
        Observed actions.
    eta, alpha, factorised, gtol
        As for :func:`fit_mle` (the same for every data set).
    mask : array_like of bool, shape (B, T), optional
        ``False`` for padding steps (data sets of different lengths).
    max_iter : int, default 100
        Newton iterations at most.
    chunk : int, default 1024
        Data sets per compiled call.
    progress : bool, optional
        Progress bar over data sets (default: when there is more than one chunk).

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

    def run(F_c: np.ndarray, a_c: np.ndarray, m_c: np.ndarray) -> tuple[jax.Array, ...]:
        with jax.enable_x64(True):  # in every thread that runs a chunk
            return _fit_chunk(
                jnp.asarray(F_c, jnp.float64),
                a_c,
                m_c,
                jnp.asarray(1.0 if eta_free else eta, jnp.float64),
                jnp.asarray(alpha_vec, jnp.float64),
                float(gtol),
                **static,
            )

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
