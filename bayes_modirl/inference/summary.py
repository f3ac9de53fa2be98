"""Numbers that summarise a fit: the per-fit part of the CLI's ``--json`` output.

:func:`summarize` turns a posterior DataTree (NUTS or Gridwalk) or a
:class:`~bayes_modirl.inference.point.PointEstimate` into a JSON-ready dict::

    {
        "n_steps": int,
        "weights": {"mean": [...], "sd": [...], "hdi_low": [...], "hdi_high": [...]},
        "eta": {"mean": float, "sd": float | None} or None,   # None when eta was fixed
        "beta": [...],                                         # point estimates of eta * w
        "action_bias": {"mean": [...], "sd": [...], "hdi_low": [...], "hdi_high": [...]}
                       or None,                                # per action; None when off
        "gamma": {"mean": [...], "sd": [...], "hdi_low": [...], "hdi_high": [...]}
                 or None,                                      # per module; None when fixed
        "fit_quality": {"log_score_per_step": ..., "uniform_log_score": ...,
                        "marginal_log_score": ..., "pseudo_r2": ..., "accuracy": ...,
                        "baseline_accuracy": ...} or None,
        "diagnostics": {"r_hat_max": ..., "ess_bulk_min": ..., "ess_tail_min": ...,
                        "divergences": ..., "warnings": [...]},
    }

Lists are in module order. For a posterior, ``mean``/``sd`` are posterior moments, the
interval is the highest-density interval of probability ``ci_prob`` (default 0.94, ArviZ's
former default; ArviZ 1.x's own default is an 0.89 equal-tailed interval), ``beta`` is the
posterior mean of ``eta * w``, R-hat is rank-normalised split R-hat and ESS the bulk and tail
ESS, all over ``w`` and a free ``eta``, and ``divergences`` counts NUTS divergent transitions
(``None`` for Gridwalk, which has none to count). ``warnings`` lists problems with the draws
in plain words, each with a remedy (see :mod:`bayes_modirl.inference.diagnostics`); when
there are any, :func:`summarize` also issues them as a
:class:`~bayes_modirl.inference.diagnostics.SamplerWarning`. For a point estimate, ``mean``
is the estimate, ``sd`` the Laplace standard error (``None`` where not defined), the
interval is the Wald interval ``mean +- z sd`` clipped to [0, 1], the sampler diagnostics
are ``None`` and ``warnings`` says whether the optimiser failed to converge. In both cases
``warnings`` starts with the data's identifiability problems
(:mod:`~bayes_modirl.inference.identifiability`), when the fit stores its data. Undefined
numbers (e.g. R-hat of constant draws) are ``None``, never NaN.

``action_bias`` summarises the intrinsic action preferences (one zero-sum value per action,
in nats, added to the logits; see :mod:`bayes_modirl.inference.model`) like the weights, but
a point estimate's Wald interval is not clipped; it is ``None`` for a fit without them.
``gamma`` summarises free discount factors (one per module, see
:mod:`bayes_modirl.inference.gamma_splines`) like the weights; it is ``None`` when the γ were fixed.
For a point estimate its Wald interval is clipped to γ's range. A γ whose posterior sd (a
point estimate's standard error) is above half its prior sd is reported in ``warnings``
(and issued as an :class:`~bayes_modirl.inference.identifiability.IdentifiabilityWarning`)
as weakly identified (:func:`~bayes_modirl.inference.identifiability.gamma_problems`), and
so is a point estimate at an end of γ's range (which has no standard error).

``fit_quality`` says how well the fit predicts the observed actions, against uniformly random
actions and against the action frequencies (see :mod:`bayes_modirl.inference.fit_quality`):
from the posterior-mean predictive probabilities of every real step (the plug-in
probabilities of a point estimate), or ``None`` when the DataTree does not hold the data (a
hierarchical population, a bare :class:`PointEstimate`). When the model does no better than
the frequencies, ``warnings`` ends with that problem and its remedies, issued as a
:class:`~bayes_modirl.inference.fit_quality.FitQualityWarning`. A fit made with its steps'
trials (``fit_arrays(trials=...)``, as every ``fit`` does) adds ``fit_quality.heldout``,
the same scores on held-out trials (:mod:`~bayes_modirl.inference.heldout`), and warns
likewise when the modules do no better there than the action preferences alone.

:func:`summarize_contrasts` summarises a hierarchical fit's group contrasts (``w_diff``,
each group's population weights minus the first group's) the same way, one entry per
contrast and module with ``p_greater_than_zero`` added; the top-level ``contrasts`` of a
study fit's JSON (:class:`~bayes_modirl.workflow.fit.StudyFit`).

A saved fit summarises to the same numbers: :func:`summarize` accepts the DataTree of a
point estimate (group ``point_estimate``) as well as a posterior, and that of a sparse
recording's fit (root attribute ``likelihood = "sparse"``;
:func:`~bayes_modirl.inference.sparse_result.summarize_sparse`).
"""

from __future__ import annotations

import json
import math
from typing import Any

import arviz_stats
import numpy as np
import scipy.stats
import xarray as xr

from bayes_modirl.inference.diagnostics import (
    sampler_diagnostics,
    sampler_problems,
    warn_sampler_problems,
)
from bayes_modirl.inference.fit_quality import (
    fit_quality,
    fit_quality_problems,
    mean_action_probs,
    warn_fit_quality,
)
from bayes_modirl.inference.heldout import heldout_problems
from bayes_modirl.inference.identifiability import (
    gamma_problems,
    identifiability_problems,
    warn_identifiability,
)
from bayes_modirl.inference.point import PointEstimate, gamma_at_end

__all__ = ["DEFAULT_CI_PROB", "summarize", "summarize_contrasts"]

DEFAULT_CI_PROB: float = 0.94
"""Default probability of the credible (or Wald) interval in summaries."""


def _number(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _numbers(xs: Any) -> list[float | None]:
    return [_number(x) for x in np.ravel(xs)]


def _hdi(dt: xr.DataTree, name: str, ci_prob: float) -> xr.DataArray:
    """Highest-density interval of a posterior variable over chains and draws: its
    non-sample dims plus ``ci_bound`` (``"lower"``, ``"upper"``)."""
    return arviz_stats.hdi(dt, prob=ci_prob, var_names=[name])[name]


def _posterior_moments(dt: xr.DataTree, name: str, ci_prob: float) -> dict[str, Any]:
    """Mean, sd and highest-density interval of a posterior vector variable."""
    x = dt["posterior"].dataset[name]
    interval = _hdi(dt, name, ci_prob)
    return {
        "mean": _numbers(x.mean(("chain", "draw")).values),
        "sd": _numbers(x.std(("chain", "draw")).values),
        "hdi_low": _numbers(interval.sel(ci_bound="lower").values),
        "hdi_high": _numbers(interval.sel(ci_bound="upper").values),
    }


def summarize_contrasts(
    dt: xr.DataTree, *, ci_prob: float = DEFAULT_CI_PROB
) -> list[dict[str, Any]]:
    """The group contrasts of a hierarchical fit, one entry per contrast and module.

    Parameters
    ----------
    dt : xarray.DataTree
        A hierarchical fit (:func:`~bayes_modirl.inference.hierarchical.run_hierarchical`);
        its posterior ``w_diff`` (chain, draw, contrast, module) holds the difference of
        every group's population weights from the first group's, labelled ``"B - A"``.
    ci_prob : float, default 0.94
        Probability of the highest-density interval (the weights' interval).

    Returns
    -------
    list of dict
        ``{"contrast": "B - A", "module": "obstacle", "mean", "sd", "hdi_low",
        "hdi_high", "p_greater_than_zero"}`` per contrast (in group order) and module (in
        module order): the posterior mean, sd and HDI of the difference as for the
        weights, and the share of draws in which it is above zero. Empty when the fit has
        one group (no ``w_diff``).
    """
    if not 0 < ci_prob < 1:
        raise ValueError(f"ci_prob must lie in (0, 1), got {ci_prob}")
    post = dt["posterior"].dataset
    if "w_diff" not in post:
        return []
    diff = post["w_diff"]
    sample_dims = ("chain", "draw")
    mean, sd = diff.mean(sample_dims), diff.std(sample_dims)
    above = (diff > 0).mean(sample_dims)
    interval = _hdi(dt, "w_diff", ci_prob)
    out = []
    for c in diff["contrast"].values:
        for m in diff["module"].values:
            at = {"contrast": c, "module": m}
            bounds = interval.sel(at)
            out.append(
                {
                    "contrast": str(c),
                    "module": str(m),
                    "mean": _number(mean.sel(at)),
                    "sd": _number(sd.sel(at)),
                    "hdi_low": _number(bounds.sel(ci_bound="lower")),
                    "hdi_high": _number(bounds.sel(ci_bound="upper")),
                    "p_greater_than_zero": _number(above.sel(at)),
                }
            )
    return out


def _summarize_posterior(dt: xr.DataTree, ci_prob: float) -> dict[str, Any]:
    post = dt["posterior"].dataset
    sample_dims = ("chain", "draw")
    bias = "action_bias" in post
    gamma = "gamma" in post
    parameters = (
        ["w"]
        + (["eta"] if "eta" in post else [])
        + (["action_bias"] if bias else [])
        + (["gamma"] if gamma else [])
    )
    diagnostics = sampler_diagnostics(dt, parameters)
    eta = None
    if "eta" in post:
        eta = {
            "mean": _number(post["eta"].mean(sample_dims)),
            "sd": _number(post["eta"].std(sample_dims)),
        }
    return {
        "n_steps": int(dt["observed_data"].dataset["action"].size),
        "weights": _posterior_moments(dt, "w", ci_prob),
        "eta": eta,
        "beta": _numbers(post["beta"].mean(sample_dims).values),
        "action_bias": _posterior_moments(dt, "action_bias", ci_prob) if bias else None,
        "gamma": _posterior_moments(dt, "gamma", ci_prob) if gamma else None,
        "fit_quality": None,
        "diagnostics": {
            "r_hat_max": diagnostics["r_hat_max"],
            "ess_bulk_min": diagnostics["ess_bulk_min"],
            "ess_tail_min": diagnostics["ess_tail_min"],
            "divergences": diagnostics["divergences"],
            "warnings": sampler_problems(
                diagnostics,  # a sparse cohort cannot fix eta
                eta_free="eta" in post and dt.attrs.get("likelihood") != "sparse-laplace",
            ),
        },
    }


def _wald(
    x: np.ndarray, sd: np.ndarray | None, ci_prob: float, bounds: tuple[float, float] | None
) -> dict[str, Any]:
    """Estimate, standard error and Wald interval (clipped to ``bounds``) of a vector."""
    if sd is None:
        return {
            "mean": _numbers(x),
            "sd": [None] * x.size,
            "hdi_low": [None] * x.size,
            "hdi_high": [None] * x.size,
        }
    z = scipy.stats.norm.ppf(0.5 + ci_prob / 2.0)
    low, high = x - z * sd, x + z * sd
    if bounds is not None:
        low, high = np.clip(low, *bounds), np.clip(high, *bounds)
    return {
        "mean": _numbers(x),
        "sd": _numbers(sd),
        "hdi_low": _numbers(low),
        "hdi_high": _numbers(high),
    }


def _summarize_point(est: PointEstimate, ci_prob: float) -> dict[str, Any]:
    eta = None
    if est.eta_free:
        eta = {"mean": _number(est.eta), "sd": None if est.eta_sd is None else _number(est.eta_sd)}
    problems = []
    if not est.converged:
        problems.append(
            f"the optimiser did not converge ({est.message}); the estimate may not be the "
            f"optimum: check the data for identifiability or use a sampler (--method nuts)"
        )
    return {
        "n_steps": int(est.n_steps),
        "weights": _wald(est.w, est.w_sd, ci_prob, (0.0, 1.0)),
        "eta": eta,
        "beta": _numbers(est.beta),
        "action_bias": None
        if est.action_bias is None
        else _wald(est.action_bias, est.action_bias_sd, ci_prob, None),
        "gamma": None
        if est.gamma is None
        else _wald(est.gamma, est.gamma_sd, ci_prob, _gamma_range(est.details)),
        "fit_quality": None,
        "diagnostics": {
            "r_hat_max": None,
            "ess_bulk_min": None,
            "ess_tail_min": None,
            "divergences": None,
            "warnings": problems,
        },
    }


def _gamma_range(details: dict[str, float]) -> tuple[float, float]:
    """The range of a point estimate's free γ (default [0.5, 0.99])."""
    return float(details.get("gamma_low", 0.5)), float(details.get("gamma_high", 0.99))


def _point_from_datatree(dt: xr.DataTree) -> PointEstimate:
    """The :class:`PointEstimate` stored in a point estimate's DataTree (see ``fit_arrays``)."""
    point = dt["point_estimate"].dataset
    attrs = dt.attrs
    names = ("w_sd", "eta_sd", "action_bias", "action_bias_sd", "gamma", "gamma_sd")
    optional = {k: np.asarray(point[k].values) for k in names if k in point}
    details = {k: float(attrs[k]) for k in ("gamma_low", "gamma_high") if k in attrs}
    return PointEstimate(
        method=str(attrs.get("method", "point")),
        w=np.asarray(point["w"].values),
        eta=float(point["eta"].values),
        beta=np.asarray(point["beta"].values),
        eta_free=attrs.get("eta") == "free",
        n_steps=int(dt["observed_data"].dataset["action"].size),
        log_likelihood=float(point["log_likelihood"].values),
        converged=bool(attrs.get("converged", 1)),
        message=str(attrs.get("message", "")),
        iterations=int(attrs.get("iterations", 0)),
        objective=float(attrs.get("objective", np.nan)),
        w_sd=optional.get("w_sd"),
        eta_sd=None if "eta_sd" not in optional else float(optional["eta_sd"]),
        action_bias=optional.get("action_bias"),
        action_bias_sd=optional.get("action_bias_sd"),
        gamma=optional.get("gamma"),
        gamma_sd=optional.get("gamma_sd"),
        details=details,
    )


def _gamma_at_end(est: PointEstimate, modules: list[str], low: float, high: float) -> list[str]:
    """Modules whose γ estimate lies at an end of its range (no standard error there)."""
    at_end = gamma_at_end(est.gamma, low, high)
    return [
        f"the estimated discount factor of module {m!r} lies at the end of its range "
        f"({g:.3f} in [{low}, {high}]): the likelihood increases up to the bound, so the "
        f"estimate has no standard error; use a sampler (--method nuts) or fix it "
        f"(--gamma {m}=VALUE)"
        for m, g, end in zip(modules, est.gamma, at_end, strict=True)
        if end
    ]


def _predictive_probs(dt: xr.DataTree) -> tuple[np.ndarray, np.ndarray] | None:
    """Predictive probabilities (T, A) and observed actions (T,) of a fit's real steps.

    Taken from a stored ``predictive_mean`` group (``action_prob``, as in a hierarchical
    subject's view), else computed from the draws (posterior mean) or the point estimate
    (plug-in) and the stored features; ``None`` when the DataTree holds no data.
    """
    if "observed_data" not in dt.children:
        return None
    actions = np.asarray(dt["observed_data"].dataset["action"].values)
    if "predictive_mean" in dt.children:
        return np.asarray(dt["predictive_mean"].dataset["action_prob"].values), actions
    if "constant_data" not in dt.children or "F" not in dt["constant_data"].dataset:
        return None
    const = dt["constant_data"].dataset
    F = np.asarray(const["F"].values)
    if "point_estimate" in dt.children:
        params = dt["point_estimate"].dataset
    else:
        params = dt["posterior"].dataset.stack(sample=("chain", "draw")).transpose("sample", ...)
    draws = {k: np.asarray(params[k].values) for k in ("w", "eta", "action_bias") if k in params}
    if "point_estimate" not in dt.children:
        draws.setdefault("eta", np.asarray(const["eta"].values) if "eta" in const else 1.0)
    probs = mean_action_probs(F, draws["w"], draws["eta"], draws.get("action_bias"))
    if "step_row" in const:
        probs = probs[np.asarray(const["step_row"].values)]
    return probs, actions


def _data_problems(dt: xr.DataTree) -> list[str]:
    """Identifiability problems of the data stored in a fit's DataTree (none if not stored)."""
    if "constant_data" not in dt.children or "F" not in dt["constant_data"].dataset:
        return []
    if "observed_data" not in dt.children:
        return []
    return identifiability_problems(
        dt["constant_data"].dataset["F"].values,
        dt["observed_data"].dataset["action"].values,
        eta_free=dt.attrs.get("eta") == "free",
        modules=[str(m) for m in dt["constant_data"].dataset["module"].values],
    )


def summarize(
    fit: xr.DataTree | PointEstimate,
    *,
    ci_prob: float = DEFAULT_CI_PROB,
    warn: bool = True,
    data_problems: list[str] | None = None,
) -> dict[str, Any]:
    """Summarise a fit in the JSON schema's per-fit shape (without ``subject``/``seconds``).

    Parameters
    ----------
    fit : xarray.DataTree or PointEstimate
        A DataTree from :func:`~bayes_modirl.inference.nuts.run_nuts` or
        :func:`~bayes_modirl.inference.gridwalk.run_gridwalk` (or a view of a hierarchical
        fit), the DataTree of a point estimate (as saved by ``fit_arrays``), or a point
        estimate.
    ci_prob : float, default 0.94
        Probability of the highest-density interval (posterior) or Wald interval (point
        estimate).
    warn : bool, default True
        Issue the sampler's problems as a
        :class:`~bayes_modirl.inference.diagnostics.SamplerWarning`.
    data_problems : list of str, optional
        Identifiability problems of the data, listed first in ``warnings`` (see
        :mod:`~bayes_modirl.inference.identifiability`). Default: computed from the data
        stored in the DataTree (``constant_data`` ``F`` and the observed actions), if any.

    Returns
    -------
    dict
        See the module docstring; every value is a JSON number, string, list or ``None``.
    """
    if not 0 < ci_prob < 1:
        raise ValueError(f"ci_prob must lie in (0, 1), got {ci_prob}")
    if isinstance(fit, xr.DataTree) and fit.attrs.get("likelihood") == "sparse":
        from bayes_modirl.inference.sparse_result import summarize_sparse

        return summarize_sparse(fit, ci_prob=ci_prob, warn=warn)
    quality = None
    if isinstance(fit, xr.DataTree):
        if data_problems is None:
            data_problems = _data_problems(fit)
        predictive = _predictive_probs(fit)
        quality = None if predictive is None else fit_quality(*predictive)
        if quality is not None and "heldout" in fit.attrs:
            quality["heldout"] = json.loads(fit.attrs["heldout"])
    data_problems = data_problems or []
    tree = fit if isinstance(fit, xr.DataTree) else None
    if tree is not None and "point_estimate" in tree.children:
        fit = _point_from_datatree(tree)
    if isinstance(fit, PointEstimate):
        summary = _summarize_point(fit, ci_prob)
    else:
        summary = _summarize_posterior(fit, ci_prob)
    summary["fit_quality"] = quality
    if summary.get("gamma") is not None and tree is not None:
        group = "posterior" if "posterior" in tree.children else "point_estimate"
        modules = [str(m) for m in tree[group].dataset["module"].values]
        low = float(tree.attrs.get("gamma_low", 0.5))
        high = float(tree.attrs.get("gamma_high", 0.99))
        weak = gamma_problems(summary["gamma"]["sd"], modules, low, high)
        if isinstance(fit, PointEstimate):
            weak = _gamma_at_end(fit, modules, low, high) + weak
        if warn:
            warn_identifiability(weak, stacklevel=2, what="discount factors")
        data_problems = list(data_problems) + weak
    problems = summary["diagnostics"]["warnings"]
    poor_fit = fit_quality_problems(quality, action_bias=summary.get("action_bias") is not None)
    poor_fit += heldout_problems((quality or {}).get("heldout"))
    if warn:
        warn_sampler_problems(problems, stacklevel=2)
        warn_fit_quality(poor_fit, stacklevel=2)
    summary["diagnostics"]["warnings"] = list(data_problems) + problems + poor_fit
    return summary
