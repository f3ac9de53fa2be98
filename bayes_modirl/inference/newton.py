"""Newton's method for a smooth convex objective on the simplex, the orthant or a plane.

The batched point estimators (:func:`~bayes_modirl.inference.mle.fit_mle_batch`,
:func:`~bayes_modirl.inference.paper_ml.fit_paper_ml_batch`) minimise a convex function of a
few (N) coordinates for each of many data sets, :func:`jax.vmap`-ed. This module holds the one
solver they share, written for a single data set in pure JAX (``lax.while_loop``), so that
vmapping it gives one compiled program.

Feasible sets (``domain``):

- ``"simplex"``: ``theta >= 0`` and ``sum(theta) = 1`` (the module weights, eta fixed);
- ``"orthant"``: ``theta >= 0`` (``beta = eta * w``, eta free);
- ``"plane"``: ``sum(theta) = 1`` only (the paper's Eqs. 20 and 24, whose weights are not
  bounded).

Each step solves the Newton equations on the *free* coordinates -- all of them on the
plane; on the bounded sets those above zero and those at zero whose gradient, less the
multiplier ``lambda`` of the sum constraint, says they should grow, unless the Newton step
would push them below zero -- under ``sum(d) = 0`` where the sum is constrained. The step
is cut where a coordinate reaches zero (it then becomes exactly zero) and shortened by
halving until Armijo's condition holds. This is an active-set Newton method: on the face
that holds the optimum it converges quadratically, and a weight whose optimum is on the
boundary is found as exactly zero.

Optimality (the KKT residual, as in :mod:`~bayes_modirl.inference.mle`): with ``g`` the
objective's gradient and ``e = lambda - g``,

- simplex: ``lambda = theta . g``, residual ``max(max|theta * e|, max(e), 0)``;
- orthant: ``lambda = 0``, the same residual;
- plane: ``lambda = mean(g)``, residual ``max|e|``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp

__all__ = ["Domain", "kkt_residual", "minimise"]

Domain = Literal["simplex", "orthant", "plane"]


def _multiplier(theta: jax.Array, grad: jax.Array, domain: Domain) -> jax.Array:
    if domain == "simplex":
        return theta @ grad
    if domain == "plane":
        return jnp.mean(grad)
    return jnp.zeros((), grad.dtype)


def kkt_residual(theta: jax.Array, grad: jax.Array, domain: Domain) -> jax.Array:
    """KKT residual of ``theta`` (N,) given the objective's gradient ``grad`` (N,), shape ()."""
    excess = _multiplier(theta, grad, domain) - grad
    if domain == "plane":
        return jnp.max(jnp.abs(excess))
    return jnp.maximum(jnp.maximum(jnp.max(jnp.abs(theta * excess)), jnp.max(excess)), 0.0)


def minimise(
    objective: Callable[[jax.Array], jax.Array],
    theta0: jax.Array,
    tol: jax.Array,
    *,
    domain: Domain,
    max_iter: int,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Minimise a convex ``objective`` over ``domain`` from a feasible ``theta0`` (N,).

    Iteration stops when the KKT residual is at most ``tol``, when the predicted decrease is
    below float64 round-off (the step is then taken), when no step decreases the objective,
    or after ``max_iter`` steps. Non-finite objective values count as infinite.

    Returns
    -------
    theta : jax.Array, shape (N,)
    grad : jax.Array, shape (N,)
        The objective's gradient at ``theta``.
    kkt : jax.Array, shape ()
        The KKT residual at ``theta``.
    iterations : jax.Array of int32, shape ()
    """
    n = theta0.shape[0]
    bounded = domain != "plane"
    summed = domain != "orthant"

    def value(theta: jax.Array) -> jax.Array:
        v = objective(theta)
        return jnp.where(jnp.isfinite(v), v, jnp.inf)

    def gradient_and_value(theta: jax.Array) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
        v, g = jax.value_and_grad(value)(theta)
        return g, (v, g)

    def derivatives(theta: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        hess, (v, g) = jax.jacfwd(gradient_and_value, has_aux=True)(theta)
        return v, g, hess

    def running(state: tuple) -> jax.Array:
        theta, _, grad, _, it, stalled = state
        return (it < max_iter) & (kkt_residual(theta, grad, domain) > tol) & ~stalled

    def step(state: tuple) -> tuple:
        theta, v0, grad, hess, it, _ = state
        ridge = 1e-12 * jnp.max(jnp.abs(jnp.diag(hess))) + 1e-300

        def newton_direction(free: jax.Array) -> jax.Array:
            both = free[:, None] & free[None, :]
            h = jnp.where(both, hess, 0.0) + jnp.diag(jnp.where(free, ridge, 1.0))
            g = jnp.where(free, grad, 0.0)
            if summed:
                c = free.astype(h.dtype)[:, None]
                matrix = jnp.block([[h, c], [c.T, jnp.zeros((1, 1), h.dtype)]])
                d = jnp.linalg.solve(matrix, jnp.concatenate([-g, jnp.zeros(1, g.dtype)]))[:n]
            else:
                d = -jnp.linalg.solve(h, g)
            return jnp.where(free, d, 0.0)

        if bounded:

            def fix_blocked(_: int, free: jax.Array) -> jax.Array:
                # a coordinate at zero that the Newton step would push below zero stays there
                return free & ~((theta == 0) & (newton_direction(free) < 0))

            wants_to_grow = grad < _multiplier(theta, grad, domain)
            free = jax.lax.fori_loop(0, n, fix_blocked, (theta > 0) | wants_to_grow)
        else:
            free = jnp.ones(n, bool)
        d = newton_direction(free)
        slope = grad @ d
        done = -slope <= 1e-13 * (1.0 + jnp.abs(v0))
        shrinking = (d < 0) & bounded
        to_boundary = jnp.min(jnp.where(shrinking, theta / jnp.where(shrinking, -d, 1.0), jnp.inf))
        t0 = jnp.minimum(1.0, to_boundary)

        def moved(t: jax.Array) -> jax.Array:
            new = theta + t * d
            if not bounded:
                return new
            hit = shrinking & (theta <= -t * d * (1.0 + 1e-12))  # reaches the boundary
            new = jnp.where(hit, 0.0, jnp.maximum(new, 0.0))
            return new / jnp.sum(new) if summed else new

        def armijo(t: jax.Array, v: jax.Array) -> jax.Array:
            return v <= v0 + 1e-4 * t * slope

        def too_long(c: tuple) -> jax.Array:
            t, v = c
            return ~done & ~armijo(t, v) & (t > 2.0**-40)

        def halve(c: tuple) -> tuple:
            t, _ = c
            return t / 2, value(moved(t / 2))

        t, v = jax.lax.while_loop(too_long, halve, (t0, value(moved(t0))))
        ok = done | armijo(t, v)
        theta_new = jnp.where(ok, moved(t), theta)
        v_new, grad_new, hess_new = derivatives(theta_new)
        return theta_new, v_new, grad_new, hess_new, it + 1, ~ok | done

    v0, grad0, hess0 = derivatives(theta0)
    state = (theta0, v0, grad0, hess0, jnp.zeros((), jnp.int32), jnp.zeros((), bool))
    theta, _, grad, _, it, _ = jax.lax.while_loop(running, step, state)
    return theta, grad, kkt_residual(theta, grad, domain), it
