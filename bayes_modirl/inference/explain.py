"""Step by step: the fitted model's choice probabilities and each module's credit.

For every step ``t`` and posterior draw ``s`` the model's logits are
``η_s Σ_n w_sn F[t, n, a] + b_sa`` (:mod:`~bayes_modirl.inference.likelihood`); their
softmax gives the probability of every action. The chosen action ``a_t``'s logit minus the
mean logit over actions splits exactly into one term per module and one for the bias,

.. math::

    \\mathrm{credit}_n(t) = η\\, w_n \\big(F[t, n, a_t] - \\tfrac{1}{A} \\sum_b F[t, n, b]\\big),
    \\qquad \\mathrm{credit}_{\\mathrm{bias}}(t) = b_{a_t} - \\tfrac{1}{A} \\sum_b b_b,

each averaged over the draws: how much each module pushed the person towards what they did.
The module (or the bias) with the largest credit *drove* the step. The surprise is
``−log p̄(a_t)``, the posterior mean probability of the chosen action.

:func:`explain_steps` works on arrays and draws only; ``StudyFit.explain`` reads them from
a fit (:mod:`bayes_modirl.workflow.explain`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["BIAS", "explain_steps"]

#: The name of the action bias among the drivers.
BIAS = "bias"

#: Draws per chunk of the computation (memory ``chunk × T × A`` floats).
_CHUNK = 256


def explain_steps(
    F: np.ndarray,
    actions: np.ndarray,
    w: np.ndarray,
    eta: np.ndarray,
    bias: np.ndarray | None = None,
    *,
    ci_prob: float = 0.94,
) -> dict[str, Any]:
    """The probabilities, credits, drivers and surprise of every step under posterior draws.

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values of every step.
    actions : array_like of int, shape (T,)
        The chosen actions.
    w : array_like, shape (S, N)
        Draws of the module weights (one row for a point estimate).
    eta : array_like, shape (S,)
        Draws of η (the fixed η repeated when it was not inferred).
    bias : array_like, shape (S, A), optional
        Draws of the action bias; ``None`` when the fit has none.
    ci_prob : float, default 0.94
        Probability of the equal-tailed interval of ``p_chosen`` over the draws.

    Returns
    -------
    dict
        ``p`` (T, A): posterior mean probability of each action; ``p_chosen`` (T,), with
        ``p_chosen_low`` / ``p_chosen_high`` (T,) its interval over the draws; ``credit``
        (T, N) and ``credit_bias`` (T,) (zeros without a bias), posterior means;
        ``driver`` (T,) int: the module with the largest credit, or N for the bias;
        ``surprise`` (T,): ``−log p_chosen``.
    """
    F = np.asarray(F, float)
    actions = np.asarray(actions, int)
    w, eta = np.atleast_2d(np.asarray(w, float)), np.atleast_1d(np.asarray(eta, float))
    T, N, A = F.shape
    S = len(w)
    if w.shape != (S, N) or eta.shape != (S,):
        raise ValueError(f"draws of shape w {w.shape}, eta {eta.shape} for {N} modules")
    b = np.zeros((S, A)) if bias is None else np.asarray(bias, float).reshape(S, A)
    rows = np.arange(T)
    centred = F[rows, :, actions] - F.mean(axis=2)  # (T, N)
    beta = eta[:, None] * w  # (S, N)
    p_sum = np.zeros((T, A))
    chosen = np.empty((S, T))
    for lo in range(0, S, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        logits = np.einsum("sn,tna->sta", beta[sl], F) + b[sl, None, :]
        logits -= logits.max(axis=2, keepdims=True)
        p = np.exp(logits)
        p /= p.sum(axis=2, keepdims=True)
        p_sum += p.sum(axis=0)
        chosen[sl] = p[:, rows, actions]
    tail = (1 - ci_prob) / 2
    credit = centred * beta.mean(axis=0)  # the mean over draws of η_s w_sn, times F's part
    credit_bias = (b[:, actions] - b.mean(axis=1, keepdims=True)).mean(axis=0)
    p_mean = p_sum / S
    p_chosen = p_mean[rows, actions]
    both = np.concatenate([credit, credit_bias[:, None]], axis=1)
    if bias is None:
        both[:, N] = -np.inf  # no bias: never the driver
    return {
        "p": p_mean,
        "p_chosen": p_chosen,
        "p_chosen_low": np.quantile(chosen, tail, axis=0),
        "p_chosen_high": np.quantile(chosen, 1 - tail, axis=0),
        "credit": credit,
        "credit_bias": credit_bias,
        "driver": np.argmax(both, axis=1),
        "surprise": -np.log(p_chosen),
    }
