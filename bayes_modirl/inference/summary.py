"""Numbers that summarise a fit: the per-fit part of the CLI's ``--json`` output.

:func:`summarize` turns a posterior DataTree (NUTS or Gridwalk) or a
:class:`~bayes_modirl.inference.point.PointEstimate` into a JSON-ready dict::

    {
        "n_steps": int,
        "weights": {"mean": [...], "sd": [...], "hdi_low": [...], "hdi_high": [...]},
        "eta": {"mean": float, "sd": float | None} or None,   # None when eta was fixed
        "beta": [...],                                         # point estimates of eta * w
        "diagnostics": {"r_hat_max": ..., "ess_bulk_min": ..., "divergences": ...},
    }

Lists are in module order. For a posterior, ``mean``/``sd`` are posterior moments, the
interval is the highest-density interval of probability ``ci_prob`` (default 0.94, ArviZ's
former default; ArviZ 1.x's own default is an 0.89 equal-tailed interval), ``beta`` is the
posterior mean of ``eta * w``, R-hat is rank-normalised split R-hat and ESS is the bulk ESS,
both over ``w`` and a free ``eta``, and ``divergences`` counts NUTS divergent transitions
(``None`` for Gridwalk, which has none to count). For a point estimate, ``mean`` is the
estimate, ``sd`` the Laplace standard error (``None`` where not defined), the interval is the
Wald interval ``mean +- z sd`` clipped to [0, 1], and the diagnostics are ``None``.
Undefined numbers (e.g. R-hat of a single chain) are ``None``, never NaN.
"""

from __future__ import annotations

import math
from typing import Any

import arviz_stats
import numpy as np
import scipy.stats
import xarray as xr

from bayes_modirl.inference.point import PointEstimate

__all__ = ["DEFAULT_CI_PROB", "summarize"]

DEFAULT_CI_PROB: float = 0.94
"""Default probability of the credible (or Wald) interval in summaries."""


def _number(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _numbers(xs: Any) -> list[float | None]:
    return [_number(x) for x in np.ravel(xs)]


def _summarize_posterior(dt: xr.DataTree, ci_prob: float) -> dict[str, Any]:
    post = dt["posterior"].dataset
    w = post["w"]
    sample_dims = ("chain", "draw")
    parameters = ["w"] + (["eta"] if "eta" in post else [])
    interval = arviz_stats.hdi(dt, prob=ci_prob, var_names=["w"])["w"]
    rhat = arviz_stats.rhat(dt, var_names=parameters).dataset
    ess = arviz_stats.ess(dt, var_names=parameters, method="bulk").dataset
    rhat_all = np.concatenate([np.ravel(rhat[v].values) for v in parameters])
    ess_all = np.concatenate([np.ravel(ess[v].values) for v in parameters])
    stats = dt["sample_stats"].dataset if "sample_stats" in dt.children else None
    divergences = None
    if stats is not None and "diverging" in stats:
        divergences = int(stats["diverging"].values.sum())
    eta = None
    if "eta" in post:
        eta = {
            "mean": _number(post["eta"].mean(sample_dims)),
            "sd": _number(post["eta"].std(sample_dims)),
        }
    return {
        "n_steps": int(dt["observed_data"].dataset["action"].size),
        "weights": {
            "mean": _numbers(w.mean(sample_dims).values),
            "sd": _numbers(w.std(sample_dims).values),
            "hdi_low": _numbers(interval.sel(ci_bound="lower").values),
            "hdi_high": _numbers(interval.sel(ci_bound="upper").values),
        },
        "eta": eta,
        "beta": _numbers(post["beta"].mean(sample_dims).values),
        "diagnostics": {
            "r_hat_max": _number(np.nanmax(rhat_all)) if np.any(np.isfinite(rhat_all)) else None,
            "ess_bulk_min": _number(np.nanmin(ess_all)) if np.any(np.isfinite(ess_all)) else None,
            "divergences": divergences,
        },
    }


def _summarize_point(est: PointEstimate, ci_prob: float) -> dict[str, Any]:
    n = est.w.size
    if est.w_sd is None:
        sd = low = high = [None] * n
    else:
        z = scipy.stats.norm.ppf(0.5 + ci_prob / 2.0)
        sd = _numbers(est.w_sd)
        low = _numbers(np.clip(est.w - z * est.w_sd, 0.0, 1.0))
        high = _numbers(np.clip(est.w + z * est.w_sd, 0.0, 1.0))
    eta = None
    if est.eta_free:
        eta = {"mean": _number(est.eta), "sd": None if est.eta_sd is None else _number(est.eta_sd)}
    return {
        "n_steps": int(est.n_steps),
        "weights": {"mean": _numbers(est.w), "sd": sd, "hdi_low": low, "hdi_high": high},
        "eta": eta,
        "beta": _numbers(est.beta),
        "diagnostics": {"r_hat_max": None, "ess_bulk_min": None, "divergences": None},
    }


def summarize(
    fit: xr.DataTree | PointEstimate, *, ci_prob: float = DEFAULT_CI_PROB
) -> dict[str, Any]:
    """Summarise a fit in the JSON schema's per-fit shape (without ``subject``/``seconds``).

    Parameters
    ----------
    fit : xarray.DataTree or PointEstimate
        A DataTree from :func:`~bayes_modirl.inference.nuts.run_nuts` or
        :func:`~bayes_modirl.inference.gridwalk.run_gridwalk`, or a point estimate.
    ci_prob : float, default 0.94
        Probability of the highest-density interval (posterior) or Wald interval (point
        estimate).

    Returns
    -------
    dict
        See the module docstring; every value is a JSON number, string, list or ``None``.
    """
    if not 0 < ci_prob < 1:
        raise ValueError(f"ci_prob must lie in (0, 1), got {ci_prob}")
    if isinstance(fit, PointEstimate):
        return _summarize_point(fit, ci_prob)
    return _summarize_posterior(fit, ci_prob)
