"""Sampler diagnostics, and warnings that say what to do when a sampler is in trouble.

A posterior is only as good as the chains that drew it. :func:`sampler_diagnostics` computes,
for the parameters of a fit, the largest rank-normalised split R-hat, the smallest bulk and
tail effective sample sizes and the number of NUTS divergences; :func:`sampler_problems`
turns them into plain-language problems, each with a remedy:

- any divergent transition (NUTS could not follow the posterior's curvature): raise
  ``target_accept``, fix eta, or reparametrise;
- R-hat above :data:`RHAT_MAX` (1.01; Vehtari et al. 2021): the chains disagree, so run
  longer chains (more warm-up and draws) or fix eta, which trades off against the weights;
- a chain that never moved (constant draws, R-hat undefined): the sampler is stuck;
- bulk or tail ESS below :data:`ESS_PER_CHAIN_MIN` (100) per chain (Vehtari et al. 2021):
  means, or interval ends, are uncertain; run more draws.

:func:`warn_sampler_problems` issues them as one :class:`SamplerWarning`. Summaries
(:func:`~bayes_modirl.inference.summary.summarize`) call these, so every fit, the CLI's
``--json`` and ``summary.csv`` report the same problems.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import arviz_stats
import numpy as np
import xarray as xr

__all__ = [
    "ESS_PER_CHAIN_MIN",
    "RHAT_MAX",
    "SamplerWarning",
    "sampler_diagnostics",
    "sampler_problems",
    "warn_sampler_problems",
]

RHAT_MAX: float = 1.01
"""Largest acceptable rank-normalised split R-hat."""

ESS_PER_CHAIN_MIN: float = 100.0
"""Smallest acceptable bulk and tail ESS, per chain."""

TAIL_PROB: float = 0.9
"""Tail ESS is that of the 5 % and 95 % quantiles (Vehtari et al. 2021)."""


class SamplerWarning(UserWarning):
    """The sampler's draws may not represent the posterior (divergences, R-hat, low ESS)."""


def _number(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _label(name: str, da: xr.DataArray, index: tuple[int, ...]) -> str:
    if not index:
        return name
    coords = [
        str(da[dim].values[i]) if dim in da.coords else str(i)
        for dim, i in zip(da.dims, index, strict=True)
    ]
    return f"{name}[{', '.join(coords)}]"


def _extreme(values: xr.Dataset, worst: str) -> tuple[float | None, str | None]:
    """Largest (``worst="max"``) or smallest value over all variables, with its label."""
    best_value, best_label = None, None
    for name, da in values.data_vars.items():
        arr = np.asarray(da.values, dtype=float)
        if not np.any(np.isfinite(arr)):
            continue
        flat = np.nanargmax(arr) if worst == "max" else np.nanargmin(arr)
        index = np.unravel_index(flat, arr.shape) if arr.ndim else ()
        value = float(arr[index]) if arr.ndim else float(arr)
        if best_value is None or (value > best_value if worst == "max" else value < best_value):
            best_value, best_label = value, _label(str(name), da, tuple(int(i) for i in index))
    return best_value, best_label


def _stuck(post: xr.Dataset, var_names: Sequence[str]) -> str | None:
    """The first parameter that some chain never moved away from, while others did.

    A chain is stuck on a parameter when its draws vary by less than float32 resolution
    (``1e-6`` relative) although the draws of all chains together do vary; R-hat is then
    undefined (zero within-chain variance). Draws that are the same in every chain (a
    posterior concentrated on one Gridwalk grid point) are not stuck.
    """
    for name in var_names:
        da = post[name]
        arr = np.asarray(da.values, dtype=float)
        flat = arr.reshape(arr.shape[0], arr.shape[1], -1)  # (C, D, K)
        chain_sd = flat.std(axis=1)  # (C, K)
        resolution = 1e-6 * (1.0 + np.abs(flat.mean(axis=(0, 1))))
        moves = np.ptp(flat, axis=(0, 1)) > 0
        stuck = np.any(chain_sd <= resolution, axis=0) & moves
        if np.any(stuck):
            k = int(np.argmax(stuck))
            index = np.unravel_index(k, arr.shape[2:]) if arr.ndim > 2 else ()
            inner = da.isel(chain=0, draw=0, drop=True)
            return _label(str(name), inner, tuple(int(i) for i in index))
    return None


def sampler_diagnostics(dt: xr.DataTree, var_names: Sequence[str]) -> dict[str, Any]:
    """Convergence diagnostics of the draws of ``var_names``.

    Parameters
    ----------
    dt : xarray.DataTree
        A fit with a ``posterior`` group (chain, draw, ...) and optionally ``sample_stats``
        with ``diverging``.
    var_names : sequence of str
        Posterior variables to check (e.g. ``["w", "eta"]``).

    Returns
    -------
    dict
        ``r_hat_max``, ``ess_bulk_min``, ``ess_tail_min`` (``None`` where undefined, e.g.
        constant draws), ``divergences`` (``None`` without a ``diverging`` statistic),
        ``n_chains``, ``n_draws``, ``stuck`` (a parameter on which some chain never moved,
        or ``None``), and ``worst`` (the parameter behind each extreme, e.g.
        ``{"r_hat_max": "w[obstacle]", ...}``).
    """
    var_names = list(var_names)
    post = dt["posterior"].dataset
    # constant draws make ArviZ divide by zero; the NaN it returns is handled below
    with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rhat = arviz_stats.rhat(dt, var_names=var_names)
        ess_bulk = arviz_stats.ess(dt, var_names=var_names, method="bulk")
        ess_tail = arviz_stats.ess(dt, var_names=var_names, method="tail", prob=TAIL_PROB)
    datasets = [x.dataset if isinstance(x, xr.DataTree) else x for x in (rhat, ess_bulk, ess_tail)]
    r_max, r_at = _extreme(datasets[0], "max")
    b_min, b_at = _extreme(datasets[1], "min")
    t_min, t_at = _extreme(datasets[2], "min")
    divergences = None
    if "sample_stats" in dt.children and "diverging" in dt["sample_stats"].dataset:
        divergences = int(np.asarray(dt["sample_stats"].dataset["diverging"].values).sum())
    return {
        "r_hat_max": None if r_max is None else _number(r_max),
        "ess_bulk_min": None if b_min is None else _number(b_min),
        "ess_tail_min": None if t_min is None else _number(t_min),
        "divergences": divergences,
        "stuck": _stuck(post, var_names),
        "n_chains": int(post.sizes["chain"]),
        "n_draws": int(post.sizes["draw"]),
        "worst": {"r_hat_max": r_at, "ess_bulk_min": b_at, "ess_tail_min": t_at},
    }


def sampler_problems(diagnostics: dict[str, Any], *, eta_free: bool = False) -> list[str]:
    """Plain-language problems, each with its remedy, from :func:`sampler_diagnostics`.

    Parameters
    ----------
    diagnostics : dict
        Output of :func:`sampler_diagnostics`.
    eta_free : bool, default False
        Whether eta was inferred (then fixing it is suggested as a remedy).

    Returns
    -------
    list of str
        Empty when the draws look healthy.
    """
    problems = []
    worst = diagnostics.get("worst", {})
    fix_eta = " or fix eta (--eta NUMBER) if it is known" if eta_free else ""
    n_div = diagnostics.get("divergences")
    if n_div:
        problems.append(
            f"{n_div} divergent transitions after warm-up: NUTS could not follow the "
            f"posterior's curvature, so the draws may miss part of it; raise target_accept "
            f"(e.g. 0.95), reparametrise{fix_eta}, and do not trust the intervals until "
            f"there are none"
        )
    stuck = diagnostics.get("stuck")
    if stuck:
        problems.append(
            f"a chain never moved for {stuck} (its draws are constant, so R-hat is undefined): "
            f"the sampler is stuck; run more warm-up (--warmup), raise target_accept"
            f"{fix_eta}, and check the data's identifiability"
        )
    r_hat = diagnostics.get("r_hat_max")
    if r_hat is not None and r_hat > RHAT_MAX:
        problems.append(
            f"R-hat {r_hat:.3f} > {RHAT_MAX} for {worst.get('r_hat_max')}: the chains have not "
            f"converged to one distribution; run more warm-up and draws (--warmup, --draws)"
            f"{fix_eta}"
        )
    threshold = ESS_PER_CHAIN_MIN * diagnostics.get("n_chains", 1)
    for key, what, use in (
        ("ess_bulk_min", "bulk", "posterior means and sds"),
        ("ess_tail_min", "tail", "interval ends"),
    ):
        ess = diagnostics.get(key)
        if ess is not None and ess < threshold:
            problems.append(
                f"{what} ESS {ess:.0f} < {threshold:.0f} ({ESS_PER_CHAIN_MIN:.0f} per chain) "
                f"for {worst.get(key)}: too few effective draws for reliable {use}; run more "
                f"draws (--draws){fix_eta}"
            )
    return problems


def warn_sampler_problems(problems: Sequence[str], *, stacklevel: int = 2) -> None:
    """Issue one :class:`SamplerWarning` listing ``problems`` (nothing when empty)."""
    if problems:
        warnings.warn(
            "sampler trouble: " + "; ".join(problems), SamplerWarning, stacklevel=stacklevel + 1
        )
