"""A sparse-recording fit as a DataTree, and its summary in the fit schema.

A walker fitted by :func:`~bayes_modirl.workflow.sparse.fit_sparse` is stored like every
other fit, so that it is saved, reloaded (:func:`~bayes_modirl.workflow.fit.load_fit`) and
summarised the same way. Its DataTree (:func:`sparse_datatree`) holds:

- ``posterior`` (chain, draw): ``w`` (module), ``eta``, ``beta`` (= ``eta * w``), with the
  action bias ``action_bias`` (action) and with an inferred tracker noise ``sigma``: the
  NUTS draws, or the Laplace approximation's draws as one chain; or ``point_estimate``
  (``w``, ``eta``, ``beta``, ``action_bias``, ``log_likelihood``) for ``mle``, whose noise
  is among the sparse fields;
- ``sample_stats`` (``diverging``) for NUTS;
- root attributes ``likelihood = "sparse"``, ``method``, ``modules``, and as JSON text the
  walker's sparse fields (``sparse``: :data:`SPARSE_FIELDS`), its in-sample fit quality
  (``fit_quality``) and what the fit noticed (``notes``).

:func:`summarize_sparse` turns it into the per-fit object of the ``--json`` schema:
``n_steps`` (model steps), ``weights``, ``eta`` (``mean``, ``sd``, ``hdi_low``,
``hdi_high``), ``beta``, ``action_bias``, ``gamma`` (``None``), ``fit_quality``,
``diagnostics`` (NUTS: R-hat, ESS and divergences; the Laplace approximation's independent
draws and a point estimate have ``None`` there), plus the sparse fields.

The sparse ``fit_quality`` is in-sample, per sample interval that the likelihood counts
(:func:`sparse_quality`): the log likelihood of the samples at the estimate, at the most
likely action bias with the module weights removed (a person's own preferences alone,
:func:`~bayes_modirl.inference.latent.fit_bias_only`) and with uniformly random actions,
all at the estimated tracker noise. It is a log density of
positions (nats per interval, with the noise's scale in it), so only differences between
the three mean anything. ``fit_quality.heldout`` holds the same three scored on held-out
trials (:func:`~bayes_modirl.inference.sparse_heldout.heldout_by_trial`; ``None`` for a
walker of one trial), with their difference and its standard error; when the modules add
nothing to the preferences there (within 2 standard errors), or in-sample without it,
``warnings`` says so.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import xarray as xr

from bayes_modirl.inference.diagnostics import sampler_diagnostics, sampler_problems

__all__ = [
    "SPARSE_FIELDS",
    "SPARSE_QUALITY_KEYS",
    "sparse_datatree",
    "sparse_quality",
    "summarize_sparse",
]

SPARSE_FIELDS: tuple[str, ...] = (
    "n_intervals",
    "sigma",
    "log_likelihood",
    "step_ratio",
    "speed_m_s",
    "position",
    "gait_hz",
    "trials",
)
"""The per-walker fields of a sparse fit's summary beyond the fit schema's (see
:func:`~bayes_modirl.workflow.sparse.fit_sparse`)."""

SPARSE_QUALITY_KEYS: tuple[str, ...] = (
    "log_score_per_interval",
    "bias_only_log_score_per_interval",
    "uniform_log_score_per_interval",
)
"""The keys of a sparse fit's ``fit_quality`` (nats per counted sample interval)."""


def _number(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def sparse_quality(arrays: Any, est: dict[str, Any], n_intervals: int) -> dict[str, Any]:
    """In-sample log scores per interval of the model, the action bias alone and uniform actions.

    Parameters
    ----------
    arrays : LatentArrays or TrackingArrays
        The likelihood's arrays of the final fit.
    est : dict
        The estimate (``w``, ``eta``, ``action_bias`` or ``None``, ``sigma``,
        ``log_likelihood``) of :func:`~bayes_modirl.inference.latent.fit_latent_map`.
    n_intervals : int
        The sample intervals the likelihood counts (those not skipped for their timing).

    Returns
    -------
    dict
        :data:`SPARSE_QUALITY_KEYS` (``bias_only_...`` is ``None`` without an action bias)
        and ``unit`` (``"sample interval"``).
    """
    from bayes_modirl.inference.latent import fit_bias_only, log_likelihood_at

    n = max(int(n_intervals), 1)
    uniform = log_likelihood_at(arrays, est["w"], 0.0, None, est["sigma"])
    alone = None
    if est.get("action_bias") is not None:
        alone = fit_bias_only(arrays, est["sigma"])[1]
    return {
        "log_score_per_interval": _number(est["log_likelihood"] / n),
        "bias_only_log_score_per_interval": None if alone is None else _number(alone / n),
        "uniform_log_score_per_interval": _number(uniform / n),
        "unit": "sample interval",
    }


def _quality_problems(quality: dict[str, Any] | None) -> list[str]:
    """A problem when the modules add nothing to the action bias: on held-out trials,
    a difference within 2 standard errors of 0; without them (one trial), in-sample."""
    if not quality:
        return []
    held = quality.get("heldout")
    if held:
        from bayes_modirl.inference.heldout import heldout_problems

        return heldout_problems(held, unit="sample interval")
    score = quality.get("log_score_per_interval")
    alone = quality.get("bias_only_log_score_per_interval")
    if score is None or alone is None or score > alone:
        return []
    return [
        f"the module weights explain the samples no better than the action preferences "
        f"alone: {score:.3f} nats per interval against {alone:.3f} with the weights removed "
        "(in-sample); the modules do not explain where the walker goes"
    ]


def sparse_datatree(
    *,
    method: str,
    modules: tuple[str, ...],
    estimate: dict[str, Any],
    draws: dict[str, np.ndarray] | None,
    diverging: np.ndarray | None,
    fields: dict[str, Any],
    quality: dict[str, Any],
    notes: list[str],
    attrs: dict[str, Any] | None = None,
) -> xr.DataTree:
    """The DataTree of one walker's sparse fit (see the module docstring).

    Parameters
    ----------
    method : str
        ``"laplace"``, ``"nuts"`` or ``"mle"``.
    modules : tuple of str, length N
    estimate : dict
        The maximum-likelihood estimate (``w`` (N,), ``eta``, ``action_bias`` (A,) or
        ``None``, ``sigma``, ``log_likelihood``).
    draws : dict of numpy.ndarray, optional
        Posterior draws by name, each (chains, draws, ...): ``w`` (..., N), ``eta``,
        ``action_bias`` (..., A), ``sigma`` where inferred; ``None`` for ``mle``.
    diverging : numpy.ndarray of bool, shape (chains, draws), optional
        NUTS's divergent transitions.
    fields : dict
        The walker's :data:`SPARSE_FIELDS` and ``n_steps``.
    quality : dict
        :func:`sparse_quality`.
    notes : list of str
        What the fit noticed (its warnings so far).
    attrs : dict, optional
        More root attributes (the fit's settings).

    Returns
    -------
    xarray.DataTree
    """
    import arviz_base

    from bayes_modirl.inference._datatree import fit_attrs

    root = {
        **fit_attrs(method, modules, **(attrs or {})),
        "likelihood": "sparse",
        "sparse": json.dumps(fields, default=float),
        "fit_quality": json.dumps(quality),
        "notes": json.dumps(list(notes)),
    }
    coords = {"module": list(modules)}
    dims = {"w": ["module"], "beta": ["module"], "action_bias": ["action"]}
    if draws is None:
        point = {
            "w": np.asarray(estimate["w"]),
            "eta": np.asarray(estimate["eta"]),
            "beta": np.asarray(estimate["eta"] * np.asarray(estimate["w"])),
            "log_likelihood": np.asarray(estimate["log_likelihood"]),
        }
        if estimate.get("action_bias") is not None:
            point["action_bias"] = np.asarray(estimate["action_bias"])
        tree = arviz_base.from_dict(
            {"point_estimate": point},
            dims=dims,
            coords=coords,
            sample_dims=[],
        )
    else:
        post = {k: np.asarray(v) for k, v in draws.items()}
        post["beta"] = post["eta"][..., None] * post["w"]
        groups: dict[str, Any] = {"posterior": post}
        if diverging is not None:
            groups["sample_stats"] = {"diverging": np.asarray(diverging)}
        tree = arviz_base.from_dict(groups, dims=dims, coords=coords)
    tree.attrs.update(root)
    return tree


def _scalar(tree: xr.DataTree, name: str, ci_prob: float) -> dict[str, Any]:
    """Mean, sd and HDI of a scalar posterior variable."""
    from bayes_modirl.inference.summary import _posterior_moments

    return {k: v[0] for k, v in _posterior_moments(tree, name, ci_prob).items()}


def _point_moments(x: Any) -> dict[str, Any]:
    values = [_number(v) for v in np.ravel(x)]
    n = len(values)
    return {"mean": values, "sd": [None] * n, "hdi_low": [None] * n, "hdi_high": [None] * n}


def summarize_sparse(tree: xr.DataTree, *, ci_prob: float, warn: bool = True) -> dict[str, Any]:
    """The per-fit summary of a sparse fit's DataTree (see the module docstring).

    Parameters
    ----------
    tree : xarray.DataTree
        From :func:`sparse_datatree` (or reloaded from its NetCDF file).
    ci_prob : float
        Probability of the highest-density intervals.
    warn : bool, default True
        Issue the sampler's and the fit quality's problems as Python warnings.

    Returns
    -------
    dict
    """
    from bayes_modirl.inference.diagnostics import warn_sampler_problems
    from bayes_modirl.inference.summary import _posterior_moments

    fields = json.loads(tree.attrs["sparse"])
    quality = json.loads(tree.attrs["fit_quality"])
    notes = list(json.loads(tree.attrs["notes"]))
    none = {"r_hat_max": None, "ess_bulk_min": None, "ess_tail_min": None, "divergences": None}
    problems: list[str] = []
    if "point_estimate" in tree.children:
        point = tree["point_estimate"].dataset
        weights = _point_moments(point["w"].values)
        eta = _point_moments(point["eta"].values)
        eta = {k: v[0] for k, v in eta.items()}
        beta = [_number(v) for v in point["beta"].values]
        bias = _point_moments(point["action_bias"].values) if "action_bias" in point else None
        diagnostics = dict(none)
    else:
        post = tree["posterior"].dataset
        weights = _posterior_moments(tree, "w", ci_prob)
        eta = _scalar(tree, "eta", ci_prob)
        beta = [_number(v) for v in post["beta"].mean(("chain", "draw")).values]
        bias = _posterior_moments(tree, "action_bias", ci_prob) if "action_bias" in post else None
        if "sigma" in post:
            fields["sigma"] = _scalar(tree, "sigma", ci_prob)
        if "sample_stats" in tree.children:
            found = sampler_diagnostics(tree, ["w", "eta"])
            diagnostics = {k: found[k] for k in none}
            problems = sampler_problems(found, eta_free=True)
        else:
            diagnostics = dict(none)
    poor = _quality_problems(quality)
    if warn:
        from bayes_modirl.inference.fit_quality import warn_fit_quality

        warn_sampler_problems(problems, stacklevel=2)
        warn_fit_quality(poor, stacklevel=2)
    diagnostics["warnings"] = notes + problems + poor
    return {
        "n_steps": int(fields.pop("n_steps")),
        "weights": weights,
        "eta": eta,
        "beta": beta,
        "action_bias": bias,
        "gamma": None,
        "fit_quality": quality,
        "diagnostics": diagnostics,
        **{k: fields.get(k) for k in SPARSE_FIELDS},
    }
