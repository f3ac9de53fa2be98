"""Hierarchical fits against the number of subjects, at a fixed number of steps each.

Each cohort is simulated with subject weights drawn around the population's
(``Dirichlet(20 * W_TRUE)``, η = 30 for everyone), then fitted with
:func:`bayes_modirl.fit` (``hierarchical=True``, η free, one logistic-normal population):
the time a user waits, summaries included. Reported per cohort: wall time, the smallest
bulk ESS of the population parameters and that ESS per second of the fit, the largest
R-hat of the population parameters, the share of transitions at NUTS's maximum tree depth,
divergences, leapfrog steps per draw, and peak resident memory of the fitting process and
of its largest worker process.

Each cohort runs in a fresh process (``python benchmarks/bench_hierarchical.py --subjects S
...`` prints one JSON line), so that peak memory is the cohort's own. Run alone::

    .venv/bin/python benchmarks/bench_hierarchical.py --subjects 10,50,200

(4 chains × (500 + 500), the issue's sizes) or through ``benchmarks/run.py --only
hierarchical`` (sizes from :mod:`benchmarks.config`).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.config import Context
from benchmarks.report import Result

__all__ = ["GROUP", "POPULATION_PARAMETERS", "measure", "run"]

GROUP = "hierarchical"
POPULATION_PARAMETERS = ("pop_w", "pop_eta", "mu", "sigma", "eta_tau", "m", "kappa")
MAX_TREE_STEPS = 1023  # 2**10 - 1 leapfrog steps: NUTS's default maximum tree depth


def measure(
    n_subjects: int,
    n_steps: int,
    *,
    chains: int | None,
    warmup: int | None,
    draws: int | None,
    method: str = "nuts",
    seed: int | None = None,
) -> dict:
    """Simulate one cohort, fit it, and return the figures (see the module docstring);
    ``chains``, ``warmup`` or ``draws`` ``None``: the fit's own default."""
    import arviz_stats as azs

    import bayes_modirl as bm
    from benchmarks import data

    S = n_subjects
    rng = np.random.default_rng(S if seed is None else seed)
    weights = rng.dirichlet(20 * np.asarray(data.W_TRUE), size=S)
    steps = data.study_steps(S, n_steps, seed=S if seed is None else seed, weights=weights)
    t = time.perf_counter()
    sampler = {"draws": draws, "warmup": warmup, "chains": chains}
    study = bm.fit(
        steps,
        hierarchical=True,
        method=method,
        qtables=data.qtables(),
        **{k: v for k, v in sampler.items() if v is not None},
    )
    seconds = time.perf_counter() - t
    dt = study.datatree
    post = dt["posterior"].dataset
    pop = [v for v in POPULATION_PARAMETERS if v in post]
    ess = min(float(np.min(azs.ess(post[v]).values)) for v in pop)
    tail = min(float(np.min(azs.ess(post[v], method="tail").values)) for v in pop)
    rhat = max(float(np.max(azs.rhat(post[v]).values)) for v in pop)
    stats = dt["sample_stats"].dataset
    out = {
        "subjects": S,
        "steps": n_steps,
        "method": method,
        "chains": int(post.sizes["chain"]),
        "warmup": warmup,
        "draws": int(post.sizes["draw"]),
        "seconds": seconds,
        "ess_bulk_min_population": ess,
        "ess_tail_min_population": tail,
        "ess_per_second": ess / seconds,
        "r_hat_max_population": rhat,
        "noncentred": dt.attrs.get("noncentred"),
        "pop_w_mean": [float(x) for x in post["pop_w"].mean(("chain", "draw")).values[0]],
        "pop_w_sd": [float(x) for x in post["pop_w"].std(("chain", "draw")).values[0]],
        "pop_eta_mean": float(post["pop_eta"].mean()) if "pop_eta" in post else None,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "peak_rss_worker_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
    }
    if "n_steps" in stats:
        n = stats["n_steps"].values
        out.update(
            leapfrogs_per_draw=float(n.mean()),
            max_tree_depth_share=float((n >= MAX_TREE_STEPS).mean()),
            divergences=int(stats["diverging"].values.sum()),
        )
    if "psis_khat" in dt.attrs:
        out["psis_khat"] = float(dt.attrs["psis_khat"])
    return out


def _in_subprocess(n_subjects: int, n_steps: int, chains: int, warmup: int, draws: int) -> dict:
    """:func:`measure` in a fresh Python process (its own peak memory)."""
    root = Path(__file__).resolve().parents[1]
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--subjects", str(n_subjects), "--steps", str(n_steps), "--chains", str(chains),
        "--warmup", str(warmup), "--draws", str(draws), "--json",
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": f"{root}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def run(ctx: Context) -> list[Result]:
    """Fit cohorts of each size in ``ctx.sizes.hier_subjects``, each in its own process."""
    s = ctx.sizes
    results, details = [], {}
    for S in s.hier_subjects:
        r = _in_subprocess(S, s.hier_steps, s.hier_chains, s.hier_warmup, s.hier_draws)
        case = f"{S} subjects x {s.hier_steps} steps"
        note = f"{s.hier_chains} x ({s.hier_warmup} + {s.hier_draws})"
        results += [
            Result(GROUP, f"{case}: fit", r["seconds"], "s", note=note),
            Result(GROUP, f"{case}: population bulk ESS / s", r["ess_per_second"], "ESS/s"),
            Result(GROUP, f"{case}: population R-hat, largest", r["r_hat_max_population"], ""),
            Result(GROUP, f"{case}: leapfrog steps per draw", r["leapfrogs_per_draw"], ""),
            Result(GROUP, f"{case}: share at maximum tree depth", r["max_tree_depth_share"], ""),
            Result(GROUP, f"{case}: divergences", r["divergences"], ""),
            Result(GROUP, f"{case}: peak RSS, largest worker", r["peak_rss_worker_mib"], "MiB"),
        ]
        details[case] = r
    ctx.details[GROUP] = details
    return results


def main(argv: list[str] | None = None) -> None:
    """Command line: one or more cohorts; a table, or one JSON line per cohort."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", default="10,50,200", help="cohort sizes (10,50,200)")
    p.add_argument("--steps", type=int, default=1200)
    p.add_argument("--chains", type=int, default=4)
    p.add_argument("--warmup", type=int, default=500)
    p.add_argument("--draws", type=int, default=500)
    p.add_argument("--method", default="nuts", choices=["nuts", "vi"])
    p.add_argument("--json", action="store_true", help="print one JSON line per cohort")
    p.add_argument(
        "--fit-defaults",
        action="store_true",
        help="the fit's own default chains, warm-up and draws (ignores those three options; "
        "in this process)",
    )
    args = p.parse_args(argv)
    if args.fit_defaults:
        args.chains = args.warmup = args.draws = None
    sizes = [int(x) for x in args.subjects.split(",")]
    for S in sizes:
        if args.json or len(sizes) == 1 or args.fit_defaults:
            r = measure(
                S, args.steps, chains=args.chains, warmup=args.warmup, draws=args.draws,
                method=args.method,
            )  # fmt: skip
        else:
            r = _in_subprocess(S, args.steps, args.chains, args.warmup, args.draws)
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
