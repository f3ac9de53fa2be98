"""Held-out fit quality of encoded steps: exact k-fold cross-validation by trial.

A fit's ``fit_quality`` is in-sample. Whether the modules explain a person's steps better
than the person's own action preferences can only be judged on steps the fit did not see:
:func:`heldout_by_trial` leaves out each trial in turn, fits on the others and scores the
trial left out, per step, for three models:

- the model, refitted on the other trials at the mode of its posterior
  (:func:`~bayes_modirl.inference.mle.fit_mle` with the model's priors of a free η and of
  the action bias, those of NUTS: the fit's η fixed or free, its action bias on or off
  and, for a free-γ fit, every module's γ refitted too, the joint softmax), and scored at
  the fold's estimate (its γ's Q-values for a free-γ fit). The priors matter where the
  likelihood alone has no maximum: a few trials in which one module's best actions are
  taken at every step where that module prefers one action drive the maximum-likelihood
  η to infinity, and the trial left out would be scored at that η (tens of nats per
  step lost for nothing but the estimator);
- the action bias alone, every module weight removed: the action frequencies of the other
  trials, with half a count added to each action (the maximum of the bias-only
  likelihood, kept off zero for an action the other trials never took);
- uniformly random actions, ``-log A``.

``difference`` is model − bias alone per step; ``difference_se`` its standard error from
the folds' spread, ``√(K var(d_k)) / T`` for the folds' summed differences ``d_k`` over
``T`` steps. The steps are padded to a few shapes
(:func:`~bayes_modirl.inference.sufficient.bucket_size`), so that fits of similar size
share the optimiser's compiled programs.
:func:`heldout_problems` says, in plain words, when the difference lies within 2 standard
errors of 0 (the modules explain nothing the preferences do not).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from bayes_modirl.inference.gamma_splines import FreeGamma

__all__ = ["HELDOUT_KEYS", "heldout_by_trial", "heldout_problems"]

HELDOUT_KEYS: tuple[str, ...] = (
    "log_score_per_step",
    "bias_only_log_score_per_step",
    "uniform_log_score",
    "difference",
    "difference_se",
)
"""The numbers of ``fit_quality.heldout`` (with ``n_folds`` and ``method``)."""


def fold_summary(per_fold: np.ndarray, n: int, method: str) -> dict[str, Any]:
    """``fit_quality.heldout`` from each fold's summed log scores.

    Parameters
    ----------
    per_fold : numpy.ndarray, shape (K, 3)
        Per fold, the left-out part's summed log score under the model, the action bias
        alone and uniform actions.
    n : int
        The steps (or intervals) scored in all.
    method : str
        How they were scored.
    """
    per_fold = np.asarray(per_fold, float)
    K = len(per_fold)
    d = per_fold[:, 0] - per_fold[:, 1]
    model, alone, uniform = per_fold.sum(axis=0) / n
    return {
        "log_score_per_step": float(model),
        "bias_only_log_score_per_step": float(alone),
        "uniform_log_score": float(uniform),
        "difference": float(d.sum() / n),
        "difference_se": float(np.sqrt(K * d.var(ddof=1)) / n),
        "n_folds": K,
        "method": method,
    }


def heldout_by_trial(
    F: np.ndarray | None,
    actions: np.ndarray,
    trials: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    eta: float | None = None,
    action_bias: bool = False,
    gamma: FreeGamma | None = None,
    eta_prior: tuple[float, float] | None = None,
    action_bias_scale: float | None = None,
) -> dict[str, Any] | None:
    """Exact k-fold cross-validation by trial of encoded steps (see the module docstring).

    Parameters
    ----------
    F : numpy.ndarray, shape (T, N, A), or None
        Unit Q-values (``None`` with ``gamma``).
    actions : numpy.ndarray of int, shape (T,)
        Observed actions.
    trials : numpy.ndarray of int, shape (T,)
        The trial of each step (any labels; padding steps are left out by ``mask``).
    mask : numpy.ndarray of bool, shape (T,), optional
        ``False`` for padding steps.
    eta : float, optional
        A fixed inverse temperature (``None``: free, refitted in each fold).
    action_bias : bool, default False
        Whether the model has the action bias.
    gamma : FreeGamma, optional
        A free-γ fit's splines and module states (T, N): each fold refits every module's
        γ with the weights, and the trial left out is scored at the fold's γ (``F`` is
        then not used, and may be ``None``).
    eta_prior : (float, float), optional
        The log-normal prior ``(mu, sigma)`` of a free η in each fold (default the model's,
        :data:`~bayes_modirl.inference.model.ETA_PRIOR`).
    action_bias_scale : float, optional
        The scale of the action bias's zero-sum normal prior in each fold (default the
        model's, :data:`~bayes_modirl.inference.model.ACTION_BIAS_SCALE`).

    Returns
    -------
    dict or None
        :data:`HELDOUT_KEYS`, ``n_folds`` and ``method``; ``None`` with fewer than two
        trials.
    """
    from bayes_modirl.inference.likelihood import pointwise_log_likelihood
    from bayes_modirl.inference.mle import Priors, fit_mle
    from bayes_modirl.inference.model import ACTION_BIAS_SCALE, ETA_PRIOR
    from bayes_modirl.inference.sufficient import bucket_size, pad_rows

    actions, trials = np.asarray(actions), np.asarray(trials)
    real = np.ones(len(actions), bool) if mask is None else np.asarray(mask, bool)
    labels = list(dict.fromkeys(trials[real].tolist()))
    if len(labels) < 2:
        return None
    A = gamma.tables.n_actions if gamma is not None else np.shape(F)[-1]
    size = bucket_size(len(actions))
    ap, realp, tp = pad_rows(size, actions, real, trials)
    free = Fp = splines = None
    if gamma is None:
        (Fp,) = pad_rows(size, np.asarray(F))
    else:
        from dataclasses import replace

        from bayes_modirl.inference.gamma_splines import features_at

        free = replace(gamma, states=pad_rows(size, np.asarray(gamma.states))[0])
        splines = gamma.tables.spline_arrays()
    priors = Priors(eta_prior or ETA_PRIOR, action_bias_scale or ACTION_BIAS_SCALE)
    per_fold = []
    for label in labels:
        test = realp & (tp == label)
        train = realp & ~test
        est = fit_mle(
            Fp, ap, eta=eta, mask=train, action_bias=action_bias, gamma=free,
            priors=priors,
        )  # fmt: skip
        features = Fp if free is None else features_at(splines, free.states, est.gamma)
        model = float(
            np.sum(
                pointwise_log_likelihood(
                    features, ap, est.w, est.eta, mask=test, bias=est.action_bias
                )
            )
        )
        counts = np.bincount(ap[train], minlength=A) + 0.5
        alone = float(np.sum(np.log(counts / counts.sum())[ap[test]]))
        per_fold.append((model, alone, -math.log(A) * int(test.sum())))
    return fold_summary(
        np.array(per_fold),
        int(real.sum()),
        f"exact {len(labels)}-fold cross-validation by trial, per step (nats): each trial "
        "scored by the posterior mode of the others under the model's priors (η "
        + (
            "free, log-normal({:.3g}, {:.3g})".format(*priors.eta)
            if eta is None
            else f"fixed at {eta:g}"
        )
        + (
            f", with the action bias, normal scale {priors.action_bias_scale:g}"
            if action_bias
            else ""
        )
        + (", every module's γ refitted" if gamma is not None else "")
        + "); the preferences alone by the other trials' action frequencies",
    )


def heldout_problems(held: dict[str, Any] | None, unit: str = "step") -> list[str]:
    """A plain-language problem when, on held-out trials, the modules do no better than
    the action preferences alone (a difference within 2 standard errors of 0, or below).

    Parameters
    ----------
    held : dict or None
        ``fit_quality.heldout`` (``None``: nothing to judge).
    unit : str, default "step"
        What the scores are per (``"sample interval"`` for a sparse fit).
    """
    if not held:
        return []
    d, se = held["difference"], held["difference_se"]
    if d > 2 * se:
        return []
    return [
        f"on held-out trials the modules predict no better than the person's own action "
        f"preferences: {d:+.3f} ± {se:.3f} nats per {unit} (model "
        f"{held['log_score_per_step']:.3f}, preferences alone "
        f"{held['bias_only_log_score_per_step']:.3f}, uniform "
        f"{held['uniform_log_score']:.3f}), within 2 standard errors of 0: the module "
        "values add nothing to which action is taken"
    ]
