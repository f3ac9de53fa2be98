r"""The paper's maximum-likelihood estimators: squared gradient of the Lagrangian (Eqs. 18-24).

Eq. 20 (``"paper-ml"``)
-----------------------
The paper maximises the log-likelihood under ``sum_n w_n = 1`` with a Lagrange multiplier
``lambda`` (Eq. 18) and, instead of maximising, minimises the squared norm of the Lagrangian's
gradient (Eq. 20). Read with the sum over ``m`` that the printed single term implies:

.. math::

    h(w, \lambda) = \sum_m \Big(\frac{\partial \log L}{\partial w_m} + \lambda\Big)^2
                    + \Big(\sum_n w_n - 1\Big)^2 .

Every critical point of the Lagrangian -- maximum, minimum or saddle -- is a zero of ``h``;
the printed equations put no bound on the weights, so ``w`` may leave ``[0, 1]``. We minimise
``h`` over ``(w, lambda)`` in float64 with Levenberg--Marquardt
(:func:`scipy.optimize.least_squares`) on the residual vector, starting from uniform weights
and the best multiplier for them, and report whether the point found is a maximum on the
constraint plane (``details["tangent_hessian_max_eigenvalue"] < 0``). With ``factorised=True``
``log L`` is Eq. 14 and the gradient is exactly the one printed after Eq. 18; the default uses
the joint likelihood, whose interior maximum this recovers.

Eq. 24 (``"paper-rml"``)
------------------------
Eq. 21 adds ``lambda_2 * sum_n |w_n|`` to the Lagrangian, with ``|x|`` smoothed as
``(x)_+ + (-x)_+`` where ``(x)_+ = x + log(1 + exp(-a x)) / a`` (Eq. 22), whose derivative is
``tanh(a x / 2)`` (Eq. 23). Eq. 24 is garbled in print (the multipliers appear outside the
squares and an extra squared term has no counterpart in Eq. 21); we read it as the same
squared gradient of the regularised Lagrangian, with ``lambda_2`` a fixed weight (the paper
uses 1e-4) rather than a second multiplier:

.. math::

    h(w, \lambda_1) = \sum_m \Big(\frac{\partial \log L}{\partial w_m} + \lambda_1
                      - \lambda_2 \tanh(a w_m / 2)\Big)^2 + \Big(\sum_n w_n - 1\Big)^2 .

The penalty enters with a minus sign, i.e. as a cost, because the text calls it sparsifying;
printed with a plus sign inside a maximisation it would reward large weights. Note that on
the simplex with ``w >= 0``, ``||w||_1 = 1`` is constant: for weights well above ``1/a`` the
penalty's gradient is the constant ``lambda_2``, which the multiplier absorbs, so Eq. 24 then
gives exactly Eq. 20's weights (with ``lambda_1`` shifted by ``lambda_2``). The penalty acts
only on weights within about ``1/a`` of zero or below it. The smoothing ``a`` is not given in
the paper; ``smoothness=100`` by default. The Bayesian counterpart of sparsity is a Dirichlet
prior with ``alpha < 1``.
"""

from __future__ import annotations

import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from bayes_modirl.errors import InputError
from bayes_modirl.inference._validate import check_data, check_eta
from bayes_modirl.inference.batch import BatchEstimate, check_batch, float64_chunks, map_chunks
from bayes_modirl.inference.likelihood import log_likelihood
from bayes_modirl.inference.newton import minimise
from bayes_modirl.inference.point import PointEstimate, simplex_tangent_basis

__all__ = ["PAPER_LAMBDA2", "fit_paper_ml", "fit_paper_ml_batch"]

PAPER_LAMBDA2: float = 1e-4
"""The regularisation weight of Eq. 24 used in the paper's simulations."""

_grad_w = jax.grad(log_likelihood, argnums=2)


@partial(jax.jit, static_argnames=("factorised",))
def _residual(
    x: jax.Array,
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    lambda2: jax.Array,
    smoothness: jax.Array,
    *,
    factorised: bool,
) -> jax.Array:
    """Gradient of the (regularised) Lagrangian, then the constraint, shape (N + 1,)."""
    w, multiplier = x[:-1], x[-1]
    grad = _grad_w(F, actions, w, eta, mask=mask, factorised=factorised)
    stationarity = grad + multiplier - lambda2 * jnp.tanh(smoothness * w / 2.0)
    return jnp.concatenate([stationarity, jnp.sum(w, keepdims=True) - 1.0])


_jacobian = jax.jit(jax.jacfwd(_residual), static_argnames=("factorised",))
_hessian_w = jax.jit(jax.hessian(log_likelihood, argnums=2), static_argnames=("factorised",))
_log_lik = jax.jit(log_likelihood, static_argnames=("factorised",))


def _fixed_eta(eta: float | None) -> float:
    """``eta``, checked; the paper's estimators refuse a free one."""
    eta = check_eta(eta)
    if eta is None:
        raise InputError("the paper's estimators need a fixed eta (the paper treats eta as known)")
    return eta


def _tangent_top_eigenvalue(hess: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of each log-likelihood Hessian ``hess`` (..., N, N) in ``w`` on
    the tangent space of the simplex, shape (...): negative at a constrained maximum; NaN
    for fewer than two modules (no tangent space)."""
    n = hess.shape[-1]
    if n < 2:
        return np.full(hess.shape[:-2], np.nan)
    basis = simplex_tangent_basis(n)
    return np.linalg.eigvalsh(basis.T @ hess @ basis).max(axis=-1)


def fit_paper_ml(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float,
    regularised: bool = False,
    lambda2: float = PAPER_LAMBDA2,
    smoothness: float = 100.0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
    max_evaluations: int = 2000,
) -> PointEstimate:
    """The paper's Eq. 20 (or, with ``regularised=True``, Eq. 24) estimate of the weights.

    Parameters
    ----------
    F, actions : array_like, shapes (T, N, A) and (T,)
        Unit Q-values and observed actions (integers in ``[0, A)``).
    eta : float
        Fixed inverse temperature (the paper treats it as known).
    regularised : bool, default False
        Minimise Eq. 24 (smoothed l1 penalty) instead of Eq. 20.
    lambda2 : float, default 1e-4
        Weight of the l1 penalty (Eq. 24 only).
    smoothness : float, default 100
        The ``alpha`` of Eqs. 22-23 (sharpness of the smoothed absolute value).
    mask : array_like of bool, shape (T,), optional
        ``False`` for padding steps.
    factorised : bool, default False
        Differentiate the paper's factorised likelihood (Eq. 14), as printed, instead of the
        joint softmax likelihood.
    max_evaluations : int, default 2000
        Limit on residual evaluations.

    Returns
    -------
    PointEstimate
        ``method`` is ``"paper-ml"`` or ``"paper-rml"``; ``multiplier`` is the Lagrange
        multiplier; ``objective`` is ``h``; ``details`` holds ``max_residual`` and
        ``tangent_hessian_max_eigenvalue`` (negative at a constrained maximum). ``w_sd`` is
        ``None``. ``converged`` means every residual is below ``1e-6`` times the number of
        real steps.
    """
    F, actions, mask = check_data(F, actions, mask)
    eta = _fixed_eta(eta)
    n = F.shape[1]
    n_real = int(mask.sum())
    static = {"factorised": bool(factorised)}

    with jax.enable_x64(True):
        args = (
            jnp.asarray(F, jnp.float64),
            jnp.asarray(actions),
            jnp.asarray(mask),
            jnp.asarray(eta, jnp.float64),
            jnp.asarray(lambda2 if regularised else 0.0, jnp.float64),
            jnp.asarray(smoothness, jnp.float64),
        )
        w0 = np.full(n, 1.0 / n)
        grad0 = np.asarray(
            _grad_w(args[0], args[1], jnp.asarray(w0), args[3], mask=args[2], **static)
        )
        x0 = np.append(w0, -grad0.mean())

        def residual(x: np.ndarray) -> np.ndarray:
            return np.asarray(_residual(jnp.asarray(x), *args, **static))

        def jacobian(x: np.ndarray) -> np.ndarray:
            return np.asarray(_jacobian(jnp.asarray(x), *args, **static))

        res = scipy.optimize.least_squares(
            residual,
            x0,
            jac=jacobian,
            method="lm",
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
            max_nfev=max_evaluations,
        )
        w = res.x[:-1]
        w_j = jnp.asarray(w)
        ll = float(_log_lik(args[0], args[1], w_j, args[3], mask=args[2], **static))
        hess = np.asarray(_hessian_w(args[0], args[1], w_j, args[3], mask=args[2], **static))

    r = res.fun
    max_residual = float(np.max(np.abs(r)))
    top_eigenvalue = float(_tangent_top_eigenvalue(hess))
    tolerance = 1e-6 * max(n_real, 1)
    return PointEstimate(
        method="paper-rml" if regularised else "paper-ml",
        w=w,
        eta=eta,
        beta=eta * w,
        eta_free=False,
        n_steps=n_real,
        log_likelihood=ll,
        converged=bool(max_residual <= tolerance),
        message=f"{res.message}; max residual {max_residual:.3g} (tolerance {tolerance:.3g})",
        iterations=int(res.nfev),
        objective=float(r @ r),
        multiplier=float(res.x[-1]),
        details={
            "max_residual": max_residual,
            "tangent_hessian_max_eigenvalue": top_eigenvalue,
        },
    )


# --------------------------------------------------------------------------- many data sets


def _smooth_l1(w: jax.Array, smoothness: jax.Array) -> jax.Array:
    """Eq. 22's ``(w)_+ + (-w)_+`` summed over modules, whose gradient is ``tanh(a w / 2)``."""
    return jnp.sum(jax.nn.softplus(smoothness * w) + jax.nn.softplus(-smoothness * w)) / smoothness


@partial(jax.jit, static_argnames=("factorised", "max_iter"))
def _fit_chunk(
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    lambda2: jax.Array,
    smoothness: jax.Array,
    *,
    factorised: bool,
    max_iter: int,
) -> tuple[jax.Array, ...]:
    """Fits and their report for a chunk of data sets (leading axis)."""
    n = F.shape[-2]

    def one(F: jax.Array, actions: jax.Array, mask: jax.Array) -> tuple[jax.Array, ...]:
        def objective(w: jax.Array) -> jax.Array:
            ll = log_likelihood(F, actions, w, eta, mask=mask, factorised=factorised)
            return lambda2 * _smooth_l1(w, smoothness) - ll

        tol = 1e-10 * jnp.maximum(jnp.sum(mask), 1)
        w0 = jnp.full(n, 1.0 / n, F.dtype)
        w, grad, _, it = minimise(objective, w0, tol, domain="plane", max_iter=max_iter)
        x = jnp.append(w, jnp.mean(grad))
        r = _residual(x, F, actions, mask, eta, lambda2, smoothness, factorised=factorised)
        ll = log_likelihood(F, actions, w, eta, mask=mask, factorised=factorised)
        hess = jax.hessian(log_likelihood, argnums=2)(
            F, actions, w, eta, mask=mask, factorised=factorised
        )
        return x, r, it, ll, hess

    return jax.vmap(one)(F, actions, mask)


def fit_paper_ml_batch(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float,
    regularised: bool = False,
    lambda2: float = PAPER_LAMBDA2,
    smoothness: float = 100.0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
    max_iter: int = 100,
    chunk: int = 1024,
    progress: bool | None = None,
) -> BatchEstimate:
    """:func:`fit_paper_ml` for B data sets at once, compiled once.

    The zeros of Eq. 20's (or Eq. 24's) ``h`` are the stationary points of the
    (regularised) log-likelihood on the plane ``sum(w) = 1``. The log-likelihood is concave
    in ``w`` (the joint one and Eq. 14's alike) and the smoothed l1 term convex, so there is
    at most one such point, the maximum on the plane. This function finds it by Newton's
    method on the plane (:func:`~bayes_modirl.inference.newton.minimise`, float64,
    :func:`jax.vmap`-ed over data sets) rather than by minimising ``h`` itself (a descent
    on ``h`` can stop at a local minimum of ``h`` that is not a zero); where
    :func:`fit_paper_ml` converges, both return the same weights to within round-off.
    The report (residuals, multiplier, convergence test) is that of :func:`fit_paper_ml`.

    Parameters
    ----------
    F, actions : array_like, shapes (B, T, N, A) and (B, T)
        Unit Q-values and observed actions of every data set (as
        :func:`~bayes_modirl.inference.batch.check_batch` takes them).
    eta, regularised, lambda2, smoothness, factorised
        As for :func:`fit_paper_ml`.
    mask : array_like of bool, shape (B, T), optional
        ``False`` for padding steps.
    max_iter, chunk, progress : int (default 100), int (default 1024), bool (optional)
        Newton steps at most, data sets per compiled call and a progress bar, as for
        :func:`~bayes_modirl.inference.mle.fit_mle_batch`.

    Returns
    -------
    BatchEstimate
        ``w`` (B, N) (not bounded to [0, 1]); ``details`` holds ``multiplier``,
        ``log_likelihood``, ``objective``, ``max_residual``,
        ``tangent_hessian_max_eigenvalue`` and ``iterations``, each (B,).
    """
    start = time.perf_counter()
    F, actions, mask = check_batch(F, actions, mask)
    eta = _fixed_eta(eta)
    static = {"factorised": bool(factorised), "max_iter": int(max_iter)}

    run = float64_chunks(_fit_chunk, eta, lambda2 if regularised else 0.0, smoothness, **static)
    x, r, it, ll, hess = map_chunks(
        run,
        (F, actions, mask),
        chunk=chunk,
        progress=progress,
        desc="Eq. 20/24 fits",
    )
    max_residual = np.max(np.abs(r), axis=1)
    top = _tangent_top_eigenvalue(hess)
    w = x[:, :-1]
    return BatchEstimate(
        method="paper-rml" if regularised else "paper-ml",
        w=w,
        eta=np.full(len(w), eta),
        converged=max_residual <= 1e-6 * np.maximum(mask.sum(axis=1), 1),
        seconds=time.perf_counter() - start,
        details={
            "multiplier": x[:, -1],
            "log_likelihood": ll,
            "objective": np.sum(r**2, axis=1),
            "max_residual": max_residual,
            "tangent_hessian_max_eigenvalue": top,
            "iterations": it,
        },
    )
