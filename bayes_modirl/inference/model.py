"""The NumPyro model of modular inverse reinforcement learning.

One function, :func:`modirl_model`, states the posterior that every sampler of the package
targets:

- ``w ~ Dirichlet(alpha)`` on the simplex (paper Eq. 17); ``alpha = 1`` (flat) by default,
  ``alpha = 0.5`` is the paper's "noninformative" choice, ``alpha < 1`` favours sparse weights;
- ``eta`` either fixed (the paper's experiments) or free with :data:`ETA_PRIOR` (see below);
- ``beta = eta * w`` recorded as a deterministic site (the conditional-logit coefficients);
- optionally, intrinsic action preferences ``action_bias`` (A,) added to the logits,
  ``eta * sum_n w_n F[t, n, a] + b_a`` (see below);
- one observed categorical action per step inside the plate ``"step"``, so that
  :func:`numpyro.infer.log_likelihood` gives the pointwise log-likelihood (for PSIS-LOO) and
  :class:`numpyro.infer.Predictive` gives posterior-predictive actions. Padding steps are
  masked out of the likelihood with :func:`numpyro.handlers.mask`.

Prior on a free eta
-------------------
With the weights on the simplex, ``eta`` is the overall scale of the action values and only
``beta = eta * w`` is identified by the data; ``eta`` and ``w`` are separated by the simplex
constraint alone. The default prior is ``eta ~ LogNormal(log 10, 1.5)``: it is positive (the
agent prefers higher values), scale-free on the log scale, and its central 95% interval
(about 0.5 to 190) runs from nearly random choice to nearly deterministic choice for unit
Q-values whose spread across actions is of order 0.1 to 1 (the default world's modules), so
the likelihood, not the prior, decides where eta lies. Change ``eta_prior`` (its ``(loc, scale)``)
when the Q-values are on another scale.

Free discount factors
---------------------
With ``gamma_tables`` given (the knots and spline coefficients of
:class:`~bayes_modirl.inference.gamma_splines.GammaSplines`), every module's discount factor is a
latent variable, ``gamma_n ~ Uniform(low, high)`` independently (default
the world layer's ``GAMMA_RANGE``, [0.5, 0.99]: from a horizon of 2 steps to
one of 100, the range the spline covers), and the unit Q-values are the spline's at those
γ (:func:`~bayes_modirl.inference.gamma_splines.q_at_gamma`, differentiable in γ). ``F`` then holds
the module *state indices* of every step (or distinct row), as numbers, in the place of the
features (see :func:`gamma_features`); collapsing steps to distinct rows therefore
collapses on the state indices, which stays exact whatever γ is.

Intrinsic action preferences
----------------------------
People go straight on more often than a softmax over module values says (on real walking
data 54-74 % of model steps, see the design notes): with ``bias_scale`` given, every action
gets its own preference ``b_a``, the same at every step. Softmax ignores a constant added to
all logits, so only differences between actions are identified; ``b`` is therefore
constrained to sum to zero, ``b ~ ZeroSumNormal(bias_scale)`` (NumPyro's, A - 1 free
parameters): a normal of covariance ``bias_scale**2 (I - J / A)``, so each ``b_a`` has prior
sd ``bias_scale * sqrt(1 - 1/A)`` and the difference between two actions sd
``bias_scale * sqrt(2)``. The default scale, :data:`ACTION_BIAS_SCALE` = 1 nat, lets an
action be several times as likely as another for reasons outside the modules (a preference
of 1.5 nats makes it 4.5 times as likely), while keeping the preferences of rarely taken
actions finite.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpyro
import numpyro.distributions as dist
from jax.typing import ArrayLike

from bayes_modirl.inference.likelihood import (
    action_log_probs,
    action_logits,
    counts_log_likelihood,
)

__all__ = [
    "ACTION_BIAS_SCALE",
    "ETA_PRIOR",
    "FactorisedSoftmax",
    "ModelOptions",
    "gamma_features",
    "modirl_model",
]

ETA_PRIOR: tuple[float, float] = (math.log(10.0), 1.5)
"""Default ``(loc, scale)`` of the LogNormal prior on a free eta."""

ACTION_BIAS_SCALE: float = 1.0
"""Default scale (nats) of the zero-sum normal prior on the intrinsic action preferences."""


@dataclasses.dataclass(frozen=True)
class ModelOptions:
    """The options of the model of one data set (see :func:`modirl_model`).

    Attributes
    ----------
    eta : float, optional
        Fixed inverse temperature; ``None`` infers it under the LogNormal prior
        ``eta_prior``.
    alpha : float or sequence of float
        Dirichlet concentration of the weights (scalar or one per module).
    eta_prior : (float, float)
        ``(loc, scale)`` of the LogNormal prior of a free eta.
    action_bias : bool
        Add intrinsic action preferences ``action_bias`` (A,), zero-sum, to the logits. A
        bias is the same at every step, so collapsed data stay exact.
    action_bias_scale : float
        Scale (nats) of their zero-sum normal prior.
    factorised : bool
        Use the paper's factorised likelihood (Eq. 14) instead of the joint softmax. The
        pointwise log-likelihood then holds Eq. 14's per-step factors, which are not
        normalised over actions (so PSIS-LOO on them is not meaningful).
    """

    eta: float | None = None
    alpha: float | Sequence[float] = 1.0
    eta_prior: tuple[float, float] = ETA_PRIOR
    action_bias: bool = False
    action_bias_scale: float = ACTION_BIAS_SCALE
    factorised: bool = False


class FactorisedSoftmax(dist.CategoricalLogits):
    """Observation model of the paper's factorised likelihood (Eq. 14), for replication.

    ``logits`` are the per-action factorised log-probabilities
    ``sum_n log_softmax(eta * w_n * F[t, n, :])``. :meth:`log_prob` returns them as they are,
    which is Eq. 14's factor for one step; they are *not* normalised over actions, so this
    is not a proper distribution over actions. :meth:`sample` draws from the normalised
    version, which equals the joint softmax of ``eta * sum_n w_n F[t, n, :]``.

    Parameters
    ----------
    logits : array_like, shape (..., A)
        Factorised per-action log-probabilities.
    """

    def log_prob(self, value: ArrayLike) -> jax.Array:
        """Eq. 14's log-factor of the observed action, shape ``batch_shape``."""
        value = jnp.broadcast_to(jnp.asarray(value), self.batch_shape)
        return jnp.take_along_axis(self.logits, value[..., None], axis=-1)[..., 0]


def gamma_features(
    F: ArrayLike, gamma_tables: tuple[ArrayLike, ArrayLike], gamma: ArrayLike, rows_last: bool
) -> jax.Array:
    """Unit Q-values of the module states coded in ``F``, at one γ per module.

    Parameters
    ----------
    F : array_like, shape (T, N, A), or (N, A, U) when ``rows_last``
        Module state indices (as numbers; constant over the action axis).
    gamma_tables : (array_like, array_like)
        Knots (G,) and spline coefficients (N, G - 1, 4, S, A)
        (:meth:`~bayes_modirl.inference.gamma_splines.GammaSplines.spline_arrays`).
    gamma : array_like, shape (N,)
        Discount factors.
    rows_last : bool
        Whether ``F`` has its rows on the last axis.

    Returns
    -------
    jax.Array
        The features, the shape of ``F``.
    """
    from bayes_modirl.inference.gamma_splines import q_at_gamma

    knots, coefficients = gamma_tables
    tables = q_at_gamma(jnp.asarray(coefficients), jnp.asarray(knots), gamma)  # (N, S, A)
    tables = tables.astype(jnp.asarray(F).dtype)
    N = tables.shape[0]
    if rows_last:
        states = jnp.asarray(F)[:, 0, :].astype(jnp.int32)  # (N, U)
        return jnp.swapaxes(tables[jnp.arange(N)[:, None], states], 1, 2)  # (N, A, U)
    states = jnp.asarray(F)[:, :, 0].astype(jnp.int32)  # (T, N)
    return tables[jnp.arange(N)[None, :], states]  # (T, N, A)


def modirl_model(
    F: ArrayLike,
    actions: ArrayLike | None = None,
    mask: ArrayLike | None = None,
    alpha: ArrayLike = 1.0,
    eta: ArrayLike | None = None,
    eta_prior: tuple[ArrayLike, ArrayLike] = ETA_PRIOR,
    counts: ArrayLike | None = None,
    bias_scale: ArrayLike | None = None,
    gamma: tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike] | None = None,
    *,
    factorised: bool = False,
) -> None:
    """NumPyro model: Dirichlet weights, fixed or LogNormal eta, softmax actions.

    All arguments except ``factorised`` may be JAX arrays, so a compiled sampler can be
    reused for new data of the same shape (``jit_model_args``); ``eta=None`` versus a number
    changes the model's structure and so its compilation.

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values ``F[t, n, a] = Q1^(n)(s_t^(n), a)``.
    actions : array_like of int, shape (T,), optional
        Observed actions; ``None`` samples them (prior or posterior predictive).
    mask : array_like of bool, shape (T,), optional
        ``False`` marks padding steps, which do not enter the likelihood.
    alpha : float or array_like, shape (N,)
        Dirichlet concentration of the weights.
    eta : float, optional
        Fixed inverse temperature; ``None`` makes it a latent variable with a
        ``LogNormal(*eta_prior)`` prior (see the module docstring).
    eta_prior : (float, float)
        ``(loc, scale)`` of the LogNormal prior of a free eta.
    counts : array_like, shape (A, U), optional
        Collapsed data, rows last (see :mod:`bayes_modirl.inference.sufficient`): ``F`` then
        has shape (N, A, U) and holds distinct rows, and ``counts[a, u]`` is the number of
        steps in row ``u`` that took action ``a``; ``actions`` and ``mask`` are unused. The
        likelihood enters as the factor ``action_counts``
        (:func:`~bayes_modirl.inference.likelihood.counts_log_likelihood`), which equals the
        summed log-likelihood of those steps.
    bias_scale : float, optional
        Scale of the zero-sum normal prior of intrinsic action preferences added to the
        logits (see the module docstring); ``None`` (default) leaves them out, which, like
        ``eta=None``, changes the model's structure.
    gamma : (array_like, array_like, float, float), optional
        Knots (G,) and spline coefficients (N, G - 1, 4, S, A) of the Q-tables as functions
        of γ, and the range ``(low, high)`` (inside the spline's grid) of γ's uniform prior:
        each module's γ is then free, and ``F`` holds module state indices instead of
        features (see the module docstring and :func:`gamma_features`).
    factorised : bool, default False
        Observe actions through the paper's factorised Eq. 14 (:class:`FactorisedSoftmax`)
        instead of the joint softmax. For replication of the paper only.

    Notes
    -----
    Sample sites: ``w`` (N,), ``eta`` () when free, ``action_bias`` (A,) with
    ``bias_scale``, ``gamma`` (N,) with ``gamma``, deterministic ``beta`` (N,),
    and the observed ``action`` (T,) (or the factor ``action_counts`` () for collapsed data).
    """
    F = jnp.asarray(F)
    N, A = F.shape[1:] if counts is None else F.shape[:2]
    concentration = jnp.broadcast_to(jnp.asarray(alpha, dtype=F.dtype), (N,))
    w = numpyro.sample("w", dist.Dirichlet(concentration))
    if gamma is not None:
        *tables, low, high = gamma
        low = jnp.broadcast_to(jnp.asarray(low, F.dtype), (N,))
        high = jnp.broadcast_to(jnp.asarray(high, F.dtype), (N,))
        g = numpyro.sample("gamma", dist.Uniform(low, high).to_event(1))
        F = gamma_features(F, tuple(tables), g, rows_last=counts is not None)
    if eta is None:
        eta = numpyro.sample("eta", dist.LogNormal(*eta_prior))
    numpyro.deterministic("beta", eta * w)
    bias = None
    if bias_scale is not None:
        scale = jnp.asarray(bias_scale, F.dtype)
        bias = numpyro.sample("action_bias", dist.ZeroSumNormal(scale, event_shape=(A,)))
    if counts is not None:
        ll = counts_log_likelihood(F, counts, w, eta, factorised=factorised, bias=bias)
        numpyro.factor("action_counts", ll)
        return
    if factorised:
        obs_dist = FactorisedSoftmax(logits=action_log_probs(F, w, eta, factorised=True, bias=bias))
    else:
        obs_dist = dist.Categorical(logits=action_logits(F, w, eta, bias))
    with (
        numpyro.plate("step", F.shape[0]),
        numpyro.handlers.mask(mask=True if mask is None else mask),
    ):
        numpyro.sample("action", obs_dist, obs=actions)
