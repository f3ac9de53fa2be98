"""How well a fit explains the observed actions, against two baselines that ignore the states.

A posterior can be sharp and its chains healthy while the model still explains the behaviour
poorly: people who go straight on most of the time, whatever the module values say, are
predicted worse by the softmax over module values than by the action frequencies alone.
:func:`fit_quality` measures this on every fit, from the predictive probability of every
action at every real (unmasked) step:

- ``log_score_per_step``: the mean over steps of ``log p(a_t | s_t)``, in nats. For a
  posterior, ``p`` is the *posterior-mean* predictive probability, the mean over draws of the
  per-step probability (so the score is the log pointwise predictive density, ``lppd``,
  divided by the number of steps); for a point estimate (``mle``, ``map``, ``paper-ml``,
  ``paper-rml``) it is the plug-in probability at the estimate. It is an in-sample score.
- ``uniform_log_score``: the same for uniformly random actions, ``-log A``.
- ``marginal_log_score``: the same for predicting every step by the observed frequency of each
  action on the same steps, ``sum_a f_a log f_a``.
- ``pseudo_r2``: McFadden's pseudo-R², ``1 - log_score_per_step / uniform_log_score``: 0 for a
  model no better than random choice, 1 for one that predicts every action with certainty,
  negative for one worse than random.
- ``accuracy``: the share of steps where the action the model found most probable was taken
  (ties go to the lowest-numbered action).
- ``baseline_accuracy``: the share of steps that took the most frequent action (what always
  guessing that action achieves).

When the model's log score is no better than the frequency baseline,
:func:`fit_quality_problems` says so in plain words with the remedies (the intrinsic action
preferences, a check of the data and their encoding), and :func:`warn_fit_quality` issues
that as a :class:`FitQualityWarning`; summaries list it with the sampler's problems.

The predictive probabilities of a posterior are :func:`mean_action_probs` of its draws,
computed in float32 by one compiled JAX function per shape bucket of rows. They cost draws x
rows x actions; beyond :data:`MAX_PREDICTIVE_VALUES` draws x rows (long recordings that are
not collapsed to distinct rows), an evenly thinned subset of the draws is used, at least
:data:`MIN_PREDICTIVE_DRAWS` of them.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from bayes_modirl.inference.sufficient import bucket_size, pad_rows

__all__ = [
    "MAX_PREDICTIVE_VALUES",
    "FitQualityWarning",
    "fit_quality",
    "fit_quality_problems",
    "mean_action_probs",
    "warn_fit_quality",
]

MAX_PREDICTIVE_VALUES: int = 20_000_000
"""Most draws x rows used for a posterior's mean predictive probabilities (then thinned)."""

MIN_PREDICTIVE_DRAWS: int = 100
"""Fewest draws a thinned posterior keeps for its mean predictive probabilities."""

_CHUNK_VALUES = 1 << 22  # draws x rows x actions per compiled call

QUALITY_KEYS: tuple[str, ...] = (
    "log_score_per_step",
    "uniform_log_score",
    "marginal_log_score",
    "pseudo_r2",
    "accuracy",
    "baseline_accuracy",
)
"""The keys of :func:`fit_quality`'s result, in order."""


class FitQualityWarning(UserWarning):
    """The model predicts the observed actions no better than their frequencies alone."""


def mean_action_probs(
    F: np.ndarray,
    w: np.ndarray,
    eta: np.ndarray | float,
    bias: np.ndarray | None = None,
    *,
    max_values: int = MAX_PREDICTIVE_VALUES,
    min_draws: int = MIN_PREDICTIVE_DRAWS,
) -> np.ndarray:
    """Mean over draws of the softmax policy's action probabilities at every row.

    The policy is the joint softmax of ``eta * sum_n w_n F[u, n, a] + bias_a`` (for a fit
    with the paper's factorised likelihood this is the normalised predictive distribution).

    Parameters
    ----------
    F : array_like, shape (U, N, A)
        Unit Q-values of each row (step or distinct row).
    w : array_like, shape (D, N) or (N,)
        Weight draws (or one estimate).
    eta : float or array_like, shape (D,)
        Inverse temperature (fixed, or one per draw).
    bias : array_like, shape (D, A) or (A,), optional
        Intrinsic action preferences added to the logits.
    max_values, min_draws : int
        Most draws x rows to use; beyond it, ``max(min_draws, max_values // U)`` draws
        evenly spaced over all draws are used.

    Returns
    -------
    numpy.ndarray, shape (U, A)
        Probabilities (computed in float32, returned as float64); each row sums to one.
    """
    F = np.asarray(F, np.float32)
    w = np.atleast_2d(np.asarray(w, np.float64))
    n_draws = len(w)
    U, _, A = F.shape
    eta = np.broadcast_to(np.asarray(eta, np.float64), (n_draws,))
    beta = eta[:, None] * w  # (D, N)
    bias = np.zeros((n_draws, A)) if bias is None else np.broadcast_to(bias, (n_draws, A))
    keep = min(n_draws, max(min_draws, max_values // max(U, 1)))
    if keep < n_draws:
        idx = np.unique(np.linspace(0, n_draws - 1, keep).round().astype(int))
        beta, bias = beta[idx], bias[idx]
    rows = bucket_size(U)  # padded, so that similar data share one compilation
    (F_in,) = pad_rows(rows, F)
    chunk = max(1, _CHUNK_VALUES // (rows * A))
    n_used = len(beta)
    beta, bias, valid = pad_rows(-(-n_used // chunk) * chunk, beta, bias, np.ones(n_used, bool))
    total = np.zeros((rows, A))
    for start in range(0, len(beta), chunk):
        part = slice(start, start + chunk)
        total += np.asarray(
            _probability_sum(
                jnp.asarray(beta[part], jnp.float32),
                jnp.asarray(bias[part], jnp.float32),
                jnp.asarray(F_in),
                jnp.asarray(valid[part]),
            ),
            np.float64,
        )
    return total[:U] / n_used


@jax.jit
def _probability_sum(beta: jax.Array, bias: jax.Array, F: jax.Array, valid: jax.Array) -> jax.Array:
    """Sum over the valid draws (d,) of softmax(beta F + bias), shape (U, A)."""
    p = jax.nn.softmax(jnp.einsum("dn,una->dua", beta, F) + bias[:, None, :], axis=-1)
    return jnp.sum(jnp.where(valid[:, None, None], p, 0.0), axis=0)


def _number(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def fit_quality(
    probs: np.ndarray, actions: np.ndarray, mask: np.ndarray | None = None
) -> dict[str, float | None]:
    """Log scores, pseudo-R² and accuracy of predictive probabilities against two baselines.

    Parameters
    ----------
    probs : array_like, shape (T, A)
        Predictive probability of every action at every step (posterior mean or plug-in).
    actions : array_like of int, shape (T,)
        Observed actions.
    mask : array_like of bool, shape (T,), optional
        ``False`` for padding steps, which are left out of every number.

    Returns
    -------
    dict
        ``log_score_per_step``, ``uniform_log_score``, ``marginal_log_score``,
        ``pseudo_r2``, ``accuracy``, ``baseline_accuracy`` (see the module docstring); all
        ``None`` when there are no real steps.
    """
    probs = np.asarray(probs, np.float64)
    actions = np.asarray(actions)
    if mask is not None:
        real = np.asarray(mask, bool)
        probs, actions = probs[real], actions[real]
    T, A = probs.shape
    if T == 0:
        return dict.fromkeys(QUALITY_KEYS)
    actions = actions.astype(np.int64)
    chosen = probs[np.arange(T), actions]
    log_score = float(np.mean(np.log(np.maximum(chosen, np.finfo(float).tiny))))
    freq = np.bincount(actions, minlength=A) / T
    seen = freq > 0
    marginal = float(np.sum(freq[seen] * np.log(freq[seen])))
    uniform = -math.log(A)
    return {
        "log_score_per_step": _number(log_score),
        "uniform_log_score": uniform,
        "marginal_log_score": _number(marginal),
        "pseudo_r2": _number(1.0 - log_score / uniform),
        "accuracy": float(np.mean(np.argmax(probs, axis=1) == actions)),
        "baseline_accuracy": float(freq.max()),
    }


def fit_quality_problems(
    quality: dict[str, float | None] | None, *, action_bias: bool = False
) -> list[str]:
    """A plain-language problem, with remedies, when the fit does not beat the frequencies.

    Parameters
    ----------
    quality : dict or None
        Output of :func:`fit_quality` (``None``: nothing to judge, e.g. a population).
    action_bias : bool, default False
        Whether the fit already had intrinsic action preferences.

    Returns
    -------
    list of str
        Empty when the model's log score is above the frequency baseline's.
    """
    if quality is None:
        return []
    score, marginal = quality.get("log_score_per_step"), quality.get("marginal_log_score")
    if score is None or marginal is None or score > marginal:
        return []
    if action_bias:
        remedy = (
            "the fit already has an action bias, so check the data and their encoding (the "
            "action set and step length against the recorded heading changes, the modules' "
            "states)"
        )
    else:
        remedy = (
            "add intrinsic action preferences (--action-bias, or action_bias=True in "
            "Python), which capture e.g. a walker who mostly goes straight on, and check the "
            "data and their encoding (the action set and step length against the recorded "
            "heading changes, the modules' states)"
        )
    return [
        f"the model predicts the actions no better than their frequencies alone: log score "
        f"{score:.3f} nats per step against {marginal:.3f} for predicting every step by how "
        f"often each action was taken (uniformly random actions: "
        f"{quality['uniform_log_score']:.3f}); the module values do not explain which action "
        f"is taken. Remedies: {remedy}"
    ]


def warn_fit_quality(problems: Sequence[str], *, stacklevel: int = 2) -> None:
    """Issue one :class:`FitQualityWarning` listing ``problems`` (nothing when empty)."""
    if problems:
        warnings.warn(
            "poor fit: " + "; ".join(problems), FitQualityWarning, stacklevel=stacklevel + 1
        )
