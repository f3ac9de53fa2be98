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
from bayes_modirl.inference._validate import check_alpha, check_data, check_eta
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
    *,
    eta_free: bool,
    factorised: bool,
) -> jax.Array:
    """Log likelihood plus Dirichlet log density (up to a constant) of ``theta``.

    ``theta`` is ``beta`` (N,) when eta is free, else ``w`` (N,).
    """
    flat = alpha == 1.0  # no prior term, so zero weights stay finite and differentiable
    safe = jnp.where(flat, 1.0, theta)
    if eta_free:
        ll = log_likelihood(F, actions, theta, 1.0, mask=mask, factorised=factorised)
        log_w = jnp.log(safe) - jnp.log(jnp.sum(theta))
    else:
        ll = log_likelihood(F, actions, theta, eta, mask=mask, factorised=factorised)
        log_w = jnp.log(safe)
    return ll + jnp.sum(jnp.where(flat, 0.0, (alpha - 1.0) * log_w))


def _from_unconstrained(u: jax.Array, eta_free: bool) -> jax.Array:
    if eta_free:
        return jnp.exp(u)
    return jax.nn.softmax(jnp.concatenate([u, jnp.zeros(1, u.dtype)]))


def _negative_log_posterior(u: jax.Array, *args: jax.Array, eta_free: bool, factorised: bool):
    theta = _from_unconstrained(u, eta_free)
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
    *,
    eta_free: bool,
    factorised: bool,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The optimality report of an estimate ``theta`` (``beta`` when eta is free, else ``w``).

    Returns the Hessian (N, N) of the log posterior in ``theta``, the log-likelihood and the
    KKT residual (see the module docstring), for one data set.
    """
    args = (F, actions, mask, eta, alpha)
    static = {"eta_free": eta_free, "factorised": factorised}
    grad = jax.grad(_log_posterior_natural)(theta, *args, **static)
    hess = jax.hessian(_log_posterior_natural)(theta, *args, **static)
    if eta_free:
        ll = log_likelihood(F, actions, theta, 1.0, mask=mask, factorised=factorised)
        kkt = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(theta * grad)), jnp.max(grad)), 0.0)
    else:
        ll = log_likelihood(F, actions, theta, eta, mask=mask, factorised=factorised)
        excess = grad - theta @ grad
        kkt = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(theta * excess)), jnp.max(excess)), 0.0)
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
    """``w``, ``eta`` and ``beta`` from ``theta`` of shape (..., N)."""
    if eta is None:
        eta_hat = theta.sum(axis=-1)
        return theta / eta_hat[..., None], eta_hat, theta
    return theta, np.full(theta.shape[:-1], float(eta)), eta * theta


def _laplace_sd(
    hess: np.ndarray, theta: np.ndarray, eta_free: bool
) -> tuple[np.ndarray | None, float | None]:
    """Delta-method standard errors of ``w`` (and eta) from the log-posterior Hessian."""
    n = theta.size
    try:
        if eta_free:
            cov_beta = np.linalg.inv(-hess)
            eta = theta.sum()
            jac = (np.eye(n) - np.outer(theta / eta, np.ones(n))) / eta
            cov_w = jac @ cov_beta @ jac.T
            var_eta = float(np.ones(n) @ cov_beta @ np.ones(n))
        else:
            basis = simplex_tangent_basis(n)
            cov_w = basis @ np.linalg.inv(-(basis.T @ hess @ basis)) @ basis.T
            var_eta = None
    except np.linalg.LinAlgError:
        return None, None
    var_w = np.diag(cov_w)
    if not np.all(np.isfinite(var_w)) or np.any(var_w < 0) or (var_eta is not None and var_eta < 0):
        return None, None
    return np.sqrt(var_w), None if var_eta is None else float(np.sqrt(var_eta))


def fit_mle(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float | None = None,
    alpha: float | Sequence[float] = 1.0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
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
    gtol : float, default 1e-9
        Gradient tolerance of the optimiser, relative to the number of real steps.
    max_iter : int, default 1000
        Iteration limit of the optimiser.

    Returns
    -------
    PointEstimate
        ``method`` is ``"mle"`` or ``"map"``; ``details`` holds ``kkt_residual``.

    Raises
    ------
    InputError
        If some ``alpha < 1`` (no posterior mode exists).
    """
    F, actions, mask = check_data(F, actions, mask)
    n = F.shape[1]
    alpha_vec, eta = _check_prior(alpha, eta, n)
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
        )

        def fun(u: np.ndarray) -> tuple[float, np.ndarray]:
            value, grad = _value_and_grad(jnp.asarray(u), *args, **static)
            return float(value), np.asarray(grad)

        def hess(u: np.ndarray) -> np.ndarray:
            return np.asarray(_hessian(jnp.asarray(u), *args, **static))

        u0 = np.full(n, -np.log(n)) if eta_free else np.zeros(n - 1)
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
        theta_j = _from_unconstrained(jnp.asarray(res.x), eta_free)
        theta = np.asarray(theta_j)
        hess_nat, ll, kkt = (np.asarray(x) for x in _optimality_jit(theta_j, *args, **static))
    w, eta_hat, beta = _natural_estimates(theta, eta)
    ll, kkt = float(ll), float(kkt)

    # The KKT conditions decide: near the optimum trust-exact may stop with a "cannot
    # improve" status because the objective no longer changes in float64.
    kkt_tol = 1e-6 * max(n_real, 1)
    converged = bool(kkt <= kkt_tol)
    message = f"{res.message}; KKT residual {kkt:.3g} (tolerance {kkt_tol:.3g})"
    w_sd, eta_sd = _laplace_sd(hess_nat, theta, eta_free)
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
    sds = [_laplace_sd(hess[b], theta[b], eta_free) for b in range(len(theta))]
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
