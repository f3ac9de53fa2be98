"""Gridwalk steps per second: the package's vectorised chains against a plain NumPy loop.

For each data length the NumPy reference (:mod:`benchmarks.numpy_gridwalk`) runs one chain;
the package runs ``C`` chains with :func:`jax.vmap` through
:func:`bayes_modirl.inference.run_gridwalk` (warm: compiled once before timing), with the
grid's log posterior tabulated once (the default for small grids) and, for comparison,
without the table. A step is one Metropolis transition of one chain, burn-in included.

Timing breakdown: the same call with one draw and no burn-in measures the fixed cost
(tabulating the grid, building the DataTree); the marginal rate excludes it.

Correctness: the reference chain's means and the package's are held against the exact grid
posterior (:func:`bayes_modirl.inference.grid_posterior`) in MCSE units.
"""

from __future__ import annotations

import warnings
from functools import partial

import numpy as np
import xarray as xr

import bayes_modirl.inference as bi
from benchmarks import data
from benchmarks.config import Context
from benchmarks.measure import repeat, timer
from benchmarks.numpy_gridwalk import gridwalk
from benchmarks.posterior import summarize_draws
from benchmarks.report import Result

__all__ = ["GROUP", "run"]

GROUP = "gridwalk"
SPEEDUP_GOAL = ">= 50"


def _exact_z(draws: np.ndarray, exact_mean: np.ndarray) -> float:
    """Largest |chain mean - exact mean| / MCSE over modules; draws (C, D, N)."""
    summary = summarize_draws(w=draws)
    return max(
        abs(summary[f"w[{n}]"]["mean"] - m) / summary[f"w[{n}]"]["mcse"]
        for n, m in enumerate(exact_mean)
    )


def _fit(
    F: np.ndarray,
    actions: np.ndarray,
    delta: float,
    chains: int,
    cache: bool,
    seed: int,
    draws: int,
    warmup: int,
) -> xr.DataTree:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one-draw chains in the overhead run
        return bi.run_gridwalk(
            F,
            actions,
            **bi.gridwalk_arguments(
                eta=data.ETA,
                delta=delta,
                chains=chains,
                draws=draws,
                warmup=warmup,
                seed=seed,
                cache=cache,
                log_likelihood=False,
                posterior_predictive=False,
            ),
        )


def run(ctx: Context) -> list[Result]:
    """Steps/s of the reference and the package, their ratio, and both against the exact grid."""
    s = ctx.sizes
    results, details = [], {}
    for T in s.gw_steps:
        F, actions = data.world_data(T, seed=0)
        with timer() as t:
            ref = gridwalk(
                F, actions, data.ETA, delta=s.gw_delta, n_steps=s.gw_reference_steps, seed=1
            )
        ref_rate = s.gw_reference_steps / t.wall
        exact = bi.grid_posterior(F, actions, eta=data.ETA, delta=s.gw_delta)
        case = f"T={T}, delta={s.gw_delta}"
        results.append(Result(GROUP, f"{case}: NumPy loop, 1 chain", ref_rate, "steps/s"))
        results.append(
            Result(
                GROUP,
                f"{case}: NumPy loop vs exact grid, max |z|",
                _exact_z(ref[None], exact.mean),
                "",
                "<= 4",
            )
        )
        row = {"reference_steps_per_s": ref_rate, "reference_seconds": t.wall, "package": {}}
        for chains in s.gw_chains:
            for cache in (True, False):
                if not cache and chains != s.gw_chains[0]:
                    continue

                fit = partial(_fit, F, actions, s.gw_delta, chains, cache)
                fit(0, s.gw_draws, s.gw_warmup)  # compile
                timings, trees = repeat(
                    lambda i, f=fit: f(i, s.gw_draws, s.gw_warmup), s.warm_repeats
                )
                wall = min(x.wall for x in timings)
                steps = chains * (s.gw_draws + s.gw_warmup)
                rate = steps / wall
                fixed = min(x.wall for x in repeat(lambda i, f=fit: f(i, 1, 0), 2)[0])
                label = f"{case}: package, {chains} chains" + ("" if cache else ", no table")
                results.append(Result(GROUP, label, rate, "steps/s", note=f"{wall:.3f} s per call"))
                results.append(
                    Result(
                        GROUP,
                        f"{label}: speed-up",
                        rate / ref_rate,
                        "x",
                        SPEEDUP_GOAL if cache else None,
                    )
                )
                if cache and chains == s.gw_chains[0]:
                    draws = trees[-1]["posterior"].dataset["w"].values
                    results.append(
                        Result(
                            GROUP,
                            f"{case}: package vs exact grid, max |z|",
                            _exact_z(draws, exact.mean),
                            "",
                            "<= 4",
                        )
                    )
                row["package"][label] = {
                    "seconds": [x.wall for x in timings],
                    "cpu_seconds": [x.cpu for x in timings],
                    "steps_per_s": rate,
                    "fixed_seconds": fixed,
                    "marginal_steps_per_s": steps / max(wall - fixed, 1e-9),
                }
        details[case] = row
    ctx.details[GROUP] = details
    return results
