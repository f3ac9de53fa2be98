r"""The softmax likelihood of observed actions given module weights.

The agent's joint action values at step ``t`` are ``Q(s_t, a) = sum_n w_n F[t, n, a]``
(paper Eq. 13) and it picks an action by softmax with inverse temperature ``eta`` (Eq. 9),
so the log-likelihood of the observed actions is (Eqs. 10 and 13)

.. math::

    \log L = \sum_t \Big[ \eta \sum_n w_n F_{t n a_t}
             - \log \sum_b \exp\big(\eta \sum_n w_n F_{t n b}\big) \Big].

This *joint* form is the default everywhere in the package: it is the model the simulated
walker follows. The paper's Eq. 14 instead writes the softmax of the sum as a product of
per-module softmaxes,

.. math::

    \log L_{\mathrm{fact}} = \sum_t \sum_n \Big[ \eta w_n F_{t n a_t}
             - \log \sum_b \exp(\eta w_n F_{t n b}) \Big],

which is not the same function of ``w`` (the second line of Eq. 11 does not follow from the
first). It is offered with ``factorised=True`` for replicating the paper only. Because
``sum_n log_softmax(eta w_n F[t, n])`` differs from ``log_softmax(eta sum_n w_n F[t])`` by a
term that does not depend on the action, the factorised form is the joint likelihood times a
weight-dependent factor that is not normalised over actions:

.. math::

    \log L_{\mathrm{fact}} = \log L + \sum_t \Big[
        \log \sum_b e^{\eta \sum_n w_n F_{t n b}} - \sum_n \log \sum_b e^{\eta w_n F_{t n b}}
    \Big].

The two agree when N = 1 and differ otherwise.

Intrinsic action preferences
----------------------------
Every function of the joint form takes an optional ``bias`` (A,): one number per action
added to the logits, ``eta * sum_n w_n F[t, n, a] + bias_a``, so that a walker who goes
straight on more often than the module values say can be described. Softmax ignores a
constant added to every logit, so only the differences between actions matter; the samplers
keep ``bias`` zero-sum. The factorised form takes no bias.

Steps with the same feature row contribute the same term, so data collapsed to distinct rows
``u`` with action counts ``C[a, u]`` (see :mod:`bayes_modirl.inference.sufficient`) give the
same log-likelihood, ``sum_u sum_a C[a, u] log p(a | F_u)``, at the cost of U rows instead of
T steps: :func:`counts_log_likelihood`, which takes its arrays with the rows last.

All functions are pure JAX, accept any leading batch shape through :func:`jax.vmap`, and use
``log_softmax`` (max-subtracted log-sum-exp), so they stay finite for ``eta`` up to 1e3 and
beyond in float32.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = [
    "action_log_probs",
    "action_logits",
    "counts_log_likelihood",
    "log_likelihood",
    "pointwise_log_likelihood",
    "simulate_actions",
]


def action_logits(
    F: ArrayLike, w: ArrayLike, eta: ArrayLike = 1.0, bias: ArrayLike | None = None
) -> jax.Array:
    """Joint action values scaled by eta, ``eta * sum_n w_n F[t, n, a]`` (paper Eq. 13).

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values.
    w : array_like, shape (N,)
        Module weights.
    eta : float or array_like, shape ()
        Inverse temperature.
    bias : array_like, shape (A,), optional
        Intrinsic action preferences added to every step's logits.

    Returns
    -------
    jax.Array, shape (T, A)
        Unnormalised log-probabilities (logits) of the joint softmax policy.
    """
    F = jnp.asarray(F)
    z = jnp.asarray(eta, dtype=F.dtype) * jnp.einsum("tna,n->ta", F, jnp.asarray(w, F.dtype))
    return z if bias is None else z + jnp.asarray(bias, F.dtype)


def action_log_probs(
    F: ArrayLike,
    w: ArrayLike,
    eta: ArrayLike = 1.0,
    *,
    factorised: bool = False,
    bias: ArrayLike | None = None,
) -> jax.Array:
    """Per-step log-probability of every action.

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values of each module for each action at each step.
    w : array_like, shape (N,)
        Module weights (on the simplex for the paper's model; any real vector works, so
        ``w = beta`` with ``eta = 1`` gives the conditional-logit form).
    eta : float or array_like, shape ()
        Inverse temperature of the softmax.
    factorised : bool, default False
        ``False``: joint softmax of ``eta * sum_n w_n F[t, n, :]`` (the package's model).
        ``True``: the paper's Eq. 14, ``sum_n log_softmax(eta * w_n * F[t, n, :])``; its rows
        do not sum to one in probability (see the module docstring).
    bias : array_like, shape (A,), optional
        Intrinsic action preferences (joint form only).

    Returns
    -------
    jax.Array, shape (T, A)
        ``log p(a | s_t)`` for every step and action.
    """
    F = jnp.asarray(F)
    w = jnp.asarray(w, dtype=F.dtype)
    eta = jnp.asarray(eta, dtype=F.dtype)
    if factorised:
        _no_factorised_bias(bias)
        per_module = jax.nn.log_softmax(eta * w[:, None] * F, axis=-1)  # (T, N, A)
        return jnp.sum(per_module, axis=-2)
    return jax.nn.log_softmax(action_logits(F, w, eta, bias), axis=-1)


def _no_factorised_bias(bias: ArrayLike | None) -> None:
    if bias is not None:
        raise ValueError("the paper's factorised likelihood takes no action bias")


def pointwise_log_likelihood(
    F: ArrayLike,
    actions: ArrayLike,
    w: ArrayLike,
    eta: ArrayLike = 1.0,
    *,
    mask: ArrayLike | None = None,
    factorised: bool = False,
    bias: ArrayLike | None = None,
) -> jax.Array:
    """Log-likelihood of each observed action.

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values.
    actions : array_like of int, shape (T,)
        Observed actions in ``[0, A)``.
    w : array_like, shape (N,)
        Module weights.
    eta : float or array_like, shape ()
        Inverse temperature.
    mask : array_like of bool, shape (T,), optional
        Steps with ``False`` contribute 0 (padding).
    factorised : bool, default False
        Use the paper's factorised Eq. 14 instead of the joint softmax.
    bias : array_like, shape (A,), optional
        Intrinsic action preferences added to the logits (joint form only).

    Returns
    -------
    jax.Array, shape (T,)
    """
    logp = action_log_probs(F, w, eta, factorised=factorised, bias=bias)
    actions = jnp.asarray(actions)
    out = jnp.take_along_axis(logp, actions[:, None], axis=-1)[:, 0]
    if mask is not None:
        out = jnp.where(jnp.asarray(mask), out, 0.0)
    return out


def log_likelihood(
    F: ArrayLike,
    actions: ArrayLike,
    w: ArrayLike,
    eta: ArrayLike = 1.0,
    *,
    mask: ArrayLike | None = None,
    factorised: bool = False,
    bias: ArrayLike | None = None,
) -> jax.Array:
    """Total log-likelihood of the observed actions (paper Eq. 10 with Eq. 13, or Eq. 14).

    Parameters are those of :func:`pointwise_log_likelihood`.

    Returns
    -------
    jax.Array, shape ()
    """
    return jnp.sum(
        pointwise_log_likelihood(F, actions, w, eta, mask=mask, factorised=factorised, bias=bias)
    )


def counts_log_likelihood(
    F: ArrayLike,
    counts: ArrayLike,
    w: ArrayLike,
    eta: ArrayLike = 1.0,
    *,
    factorised: bool = False,
    bias: ArrayLike | None = None,
) -> jax.Array:
    """Total log-likelihood of collapsed data, rows last: ``sum C[a, u] log p(a | F[:, :, u])``.

    Equal to :func:`log_likelihood` of the steps the rows stand for (up to rounding). The
    arrays put the rows on the last axis, so that every operation runs along long contiguous
    vectors (on a CPU this is several times faster than reducing over the five actions of each
    row in the (T, N, A) layout); see :mod:`bayes_modirl.inference.sufficient` for the
    collapse and the transposition.

    Parameters
    ----------
    F : array_like, shape (N, A, U)
        Distinct feature rows, ``F[n, a, u]`` the unit Q-value of module n and action a in
        row u.
    counts : array_like, shape (A, U)
        ``counts[a, u]``: number of steps in row ``u`` that took action ``a`` (any
        non-negative weights work; rows of zeros, e.g. padding, contribute nothing).
    w : array_like, shape (N,)
        Module weights.
    eta : float or array_like, shape ()
        Inverse temperature.
    factorised : bool, default False
        Use the paper's factorised Eq. 14 instead of the joint softmax.
    bias : array_like, shape (A,), optional
        Intrinsic action preferences added to the logits (joint form only). A bias is the
        same in every row, so collapsing the steps to rows stays exact.

    Returns
    -------
    jax.Array, shape ()
    """
    F = jnp.asarray(F)
    beta = jnp.asarray(eta, F.dtype) * jnp.asarray(w, F.dtype)
    counts = jnp.asarray(counts, F.dtype)
    if factorised:
        _no_factorised_bias(bias)
        z = beta[:, None, None] * F  # (N, A, U)
        logp = jnp.sum(z - jax.nn.logsumexp(z, axis=1, keepdims=True), axis=0)
    else:
        z = jnp.sum(beta[:, None, None] * F, axis=0)  # (A, U)
        if bias is not None:
            z = z + jnp.asarray(bias, F.dtype)[:, None]
        logp = z - jax.nn.logsumexp(z, axis=0)
    return jnp.sum(counts * logp)


def simulate_actions(key: jax.Array, F: ArrayLike, w: ArrayLike, eta: ArrayLike) -> jax.Array:
    """Draw one action per step from the joint softmax policy.

    Parameters
    ----------
    key : jax.Array
        PRNG key.
    F : array_like, shape (T, N, A)
        Unit Q-values.
    w : array_like, shape (N,)
        Module weights.
    eta : float
        Inverse temperature.

    Returns
    -------
    jax.Array of int32, shape (T,)
    """
    return jax.random.categorical(key, action_logits(F, w, eta), axis=-1).astype(jnp.int32)
