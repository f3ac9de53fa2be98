"""Posterior summaries shared by the benchmarks: means, MCSE, bulk ESS, agreement of two fits."""

from __future__ import annotations

import warnings

import arviz_stats
import numpy as np

__all__ = ["agreement", "min_ess", "summarize_draws"]


def summarize_draws(**draws: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean, sd, MCSE of the mean and bulk ESS of every scalar parameter.

    Parameters
    ----------
    **draws : numpy.ndarray, shape (C, D) or (C, D, N)
        Draws by chain; a trailing axis is split into ``name[0]``, ``name[1]``, ...

    Returns
    -------
    dict
        ``{parameter: {"mean", "sd", "mcse", "ess_bulk"}}``.
    """
    out = {}
    for name, x in draws.items():
        x = np.asarray(x, dtype=float)
        columns = (
            {name: x} if x.ndim == 2 else {f"{name}[{i}]": x[..., i] for i in range(x.shape[-1])}
        )
        for label, v in columns.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # short chains in quick runs
                out[label] = {
                    "mean": float(v.mean()),
                    "sd": float(v.std()),
                    "mcse": float(arviz_stats.mcse(v, method="mean")),
                    "ess_bulk": float(arviz_stats.ess(v, method="bulk")),
                }
    return out


def min_ess(summary: dict[str, dict[str, float]]) -> float:
    """Smallest bulk ESS over the parameters of :func:`summarize_draws`."""
    return min(s["ess_bulk"] for s in summary.values())


def agreement(a: dict[str, dict[str, float]], b: dict[str, dict[str, float]]) -> float:
    """Largest ``|mean_a - mean_b| / sqrt(mcse_a**2 + mcse_b**2)`` over shared parameters.

    Two correct samplers of the same posterior give values of a standard normal's size
    (below about 3.5 for a handful of parameters); a different posterior gives large ones.
    """
    z = [
        abs(a[k]["mean"] - b[k]["mean"]) / np.hypot(a[k]["mcse"], b[k]["mcse"])
        for k in a.keys() & b.keys()
    ]
    return float(max(z))
