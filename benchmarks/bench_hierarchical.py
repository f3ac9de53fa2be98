"""Hierarchical fit time against the number of subjects, at a fixed number of steps each.

Each cohort is simulated with subject weights drawn around the population's
(``Dirichlet(20 * W_TRUE)``), then fitted with :func:`bayes_modirl.fit` (``hierarchical=True``,
eta free, one population): the time a user waits, summaries included. The time per leapfrog
step shows how the cost of one gradient grows with the cohort. The fit time grows linearly
with chains x (warm-up + draws), so the benchmark uses fewer than a real analysis would.
"""

from __future__ import annotations

import time

import numpy as np

import bayes_modirl as bm
from benchmarks import data
from benchmarks.config import Context
from benchmarks.report import Result

__all__ = ["GROUP", "run"]

GROUP = "hierarchical"


def run(ctx: Context) -> list[Result]:
    """Fit cohorts of each size in ``ctx.sizes.hier_subjects``."""
    s = ctx.sizes
    results, details = [], {}
    for S in s.hier_subjects:
        rng = np.random.default_rng(S)
        weights = rng.dirichlet(20 * np.asarray(data.W_TRUE), size=S)
        steps = data.study_steps(S, s.hier_steps, seed=S, weights=weights)
        t = time.perf_counter()
        study = bm.fit(
            steps,
            hierarchical=True,
            draws=s.hier_draws,
            warmup=s.hier_warmup,
            chains=s.hier_chains,
            qtables=data.qtables(),
            progress=True,
        )
        seconds = time.perf_counter() - t
        stats = study.datatree["sample_stats"].dataset
        leapfrogs = int(stats["n_steps"].values.sum())
        divergences = int(stats["diverging"].values.sum())
        draws_total = s.hier_chains * s.hier_draws
        case = f"{S} subjects x {s.hier_steps} steps"
        note = f"{s.hier_chains} x ({s.hier_warmup} + {s.hier_draws}), {divergences} divergences"
        results += [
            Result(GROUP, f"{case}: fit", seconds, "s", note=note),
            Result(GROUP, f"{case}: leapfrog steps per draw", leapfrogs / draws_total, ""),
            Result(
                GROUP,
                f"{case}: time per leapfrog step",
                1e3 * seconds / (leapfrogs * (s.hier_warmup + s.hier_draws) / s.hier_draws),
                "ms",
                note="warm-up assumed as long as the draws",
            ),
        ]
        details[case] = {
            "seconds": seconds,
            "leapfrogs_draw_phase": leapfrogs,
            "divergences": divergences,
            "r_hat_max": max((f.summary["diagnostics"]["r_hat_max"] or 0.0) for f in study.fits),
        }
    ctx.details[GROUP] = details
    return results
