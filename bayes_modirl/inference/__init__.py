"""Inference: likelihood, NumPyro model, NUTS, Gridwalk, point estimators, summaries.

Pure functions over arrays: a feature tensor ``F`` of shape (T, N, A) with
``F[t, n, a] = Q1^(n)(s_t^(n), a)``, observed actions of shape (T,) and an optional mask.
"""

from bayes_modirl.inference._validate import DEFAULT_MODULES
from bayes_modirl.inference.likelihood import (
    action_log_probs,
    action_logits,
    log_likelihood,
    pointwise_log_likelihood,
    simulate_actions,
)
from bayes_modirl.inference.model import ETA_PRIOR, FactorisedSoftmax, modirl_model

__all__ = [
    "DEFAULT_MODULES",
    "ETA_PRIOR",
    "FactorisedSoftmax",
    "action_log_probs",
    "action_logits",
    "log_likelihood",
    "modirl_model",
    "pointwise_log_likelihood",
    "simulate_actions",
]
