"""Held-out fit quality of a sparse fit: exact k-fold cross-validation by trial.

Whether the modules explain where a person walks better than the person's own action
preferences can only be judged on samples the fit did not see. :func:`heldout_by_trial`
leaves out each of a walker's trials in turn, refits the maximum-likelihood estimate on the
others (:func:`~bayes_modirl.inference.latent.fit_latent_map`, from the full fit's
estimate) and scores the trial left out, for three models at the fold's tracker noise:

- the model (module weights, η and the action bias if fitted);
- the action bias alone, every module weight removed (η = 0), its bias fitted on the same
  trials (:func:`~bayes_modirl.inference.latent.fit_bias_only`): a person's own
  preferences;
- uniformly random actions.

The nuisance choices of the full fit (each trial's step count, lattice offsets, the
walking speed, the gait, the filtered body) are kept, so the folds cost one optimisation
each, not a whole fit. Scores are per sample interval that the likelihood counts, in
nats; they are log densities of positions (the noise's scale is in them), so only their
differences mean something. ``difference`` is model − bias alone, and ``difference_se``
its standard error from the folds' spread (``√(K var(d_k)) / N`` for the folds' summed
differences ``d_k`` and ``N`` intervals).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from bayes_modirl.inference.heldout import fold_summary
from bayes_modirl.inference.sparse_trial import SparseTrial

if TYPE_CHECKING:
    from bayes_modirl.inference.latent import LatentArrays
    from bayes_modirl.inference.tracking import TrackingArrays

__all__ = ["heldout_by_trial"]


def heldout_by_trial(
    trials: list[SparseTrial],
    arrays: LatentArrays | TrackingArrays,
    est: dict[str, Any],
    *,
    action_bias: bool,
    sigma: Any,
) -> dict[str, Any] | None:
    """Exact k-fold cross-validation by trial of a walker's sparse fit (module docstring).

    Parameters
    ----------
    trials
        The walker's trials as the full fit chose them (counts, offsets, body).
    arrays
        The full fit's likelihood arrays of those trials
        (:func:`~bayes_modirl.inference.sparse_trial.walker_arrays`): every fold runs on
        them, its trials weighted (:func:`~bayes_modirl.inference.latent.weighted_trials`),
        so the folds walk no candidates and reuse the full fit's compiled programs.
    est
        The full fit's estimate (each fold starts from it).
    action_bias, sigma
        As fitted: whether the model has the action bias; a fixed noise or ``None``.

    Returns
    -------
    dict or None
        :data:`~bayes_modirl.inference.heldout.HELDOUT_KEYS`, ``n_folds`` and ``method``
        (:func:`~bayes_modirl.inference.heldout.fold_summary`); ``None`` for a walker of
        one trial (nothing to hold out).
    """
    from bayes_modirl.inference.latent import (
        fit_bias_only,
        fit_latent_map,
        log_likelihood_at,
        weighted_trials,
    )

    if len(trials) < 2:
        return None

    def fold(k: int) -> list[float]:
        """Trial ``k``'s log likelihood under the model, the bias alone and uniform
        actions, each fitted on the other trials."""
        alone = np.arange(len(trials)) == k
        # the trials weighted 1 (fitted), 0 (held out), or the other way round (scored)
        others = weighted_trials(arrays, ~alone)
        held = weighted_trials(arrays, alone)
        fit = fit_latent_map(others, bias=action_bias, sigma=sigma, start=est)
        noise, w = fit["sigma"], fit["w"]
        bias, _ = fit_bias_only(others, noise)
        return [
            log_likelihood_at(held, w, fit["eta"], fit["action_bias"], noise),
            log_likelihood_at(held, w, 0.0, bias, noise),
            log_likelihood_at(held, w, 0.0, np.zeros_like(bias), noise),  # one program
        ]

    per_trial = np.array([fold(k) for k in range(len(trials))])  # (K, 3)
    n = sum(int((~tr.skipped).sum()) for tr in trials)
    return fold_summary(
        per_trial,
        n,
        f"exact {len(trials)}-fold cross-validation by trial, per sample interval (nats): "
        "each trial scored by the maximum-likelihood estimate of the others, the step "
        "counts, lattice offsets, speed, gait and body kept from the full fit",
    )
