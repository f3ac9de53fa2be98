"""NUTS effective samples per second against PyMC's NUTS, same model, same data.

Each engine runs in its own process (:mod:`benchmarks.fit_worker`) that fits two data sets
of the same shape: the process's wall time is the *cold* cost (interpreter start to results,
compilation included), the second fit is the *warm* cost (compiled code reused). ESS is the
smallest bulk ESS over ``w`` and ``eta``, computed by the same ArviZ function for both.

Runs: the package without and with JAX's persistent compilation cache (a first process fills
the cache, a second one is timed), and PyMC with an empty PyTensor cache and again with the
cache that run filled (what PyMC users get from their second script on). Before comparing
speed the two posteriors are compared: their means must agree within their Monte Carlo
standard errors, so that the comparison is of two samplers of one posterior.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import data
from benchmarks.config import Context
from benchmarks.measure import run_process
from benchmarks.posterior import agreement, min_ess, summarize_draws
from benchmarks.report import Result

__all__ = ["GROUP", "run", "run_worker"]

GROUP = "nuts-vs-pymc"
WORKER = Path(__file__).with_name("fit_worker.py")
RATIO_GOAL = ">= 3"


def run_worker(
    ctx: Context,
    python: str,
    engine: str,
    data_path: Path,
    name: str,
    *,
    fits: int = 2,
    cache_dir: Path | None = None,
    env: dict[str, str] | None = None,
    extra: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Run :mod:`benchmarks.fit_worker` once; its timings, peak memory and draws' summaries."""
    import time

    s = ctx.sizes
    out = ctx.workdir / "worker" / name.replace(" ", "_").replace(",", "")
    out.parent.mkdir(exist_ok=True)
    cmd = [python, str(WORKER), "--engine", engine, "--data", str(data_path), "--out", str(out)]
    cmd += ["--fits", str(fits), "--draws", str(s.draws), "--warmup", str(s.warmup)]
    cmd += ["--chains", str(s.chains), "--started", repr(time.time()), *extra]
    if cache_dir is not None:
        cmd += ["--cache-dir", str(cache_dir)]
    child_env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    child_env.update(env or {})
    proc = run_process(cmd, env=child_env, cwd=WORKER.parent.parent)
    report = json.loads(out.with_suffix(".json").read_text())
    draws = np.load(out.with_suffix(".npz"))
    summaries = [summarize_draws(w=draws["w"][i], eta=draws["eta"][i]) for i in range(fits)]
    return {
        "process_wall": proc.wall,
        "process_cpu": proc.cpu,
        "max_rss_mib": proc.max_rss_mib,
        "tree_rss_mib": proc.tree_rss_mib,
        "fit_seconds": report["seconds"],
        "start_to_first_fit": report["start_to_first_fit"],
        "import_seconds": report["import_seconds"],
        "versions": report["versions"],
        "posterior": summaries,
        "min_ess": [min_ess(x) for x in summaries],
    }


def run(ctx: Context) -> list[Result]:
    """Fit with both engines; posterior agreement, warm and cold ESS/s and their ratios."""
    s = ctx.sizes
    sets = [data.world_data(s.nuts_steps, seed) for seed in (0, 1)]
    path = ctx.workdir / "nuts_data.npz"
    np.savez(path, F=np.stack([F for F, _ in sets]), actions=np.stack([a for _, a in sets]))
    runs: dict[str, dict[str, Any]] = {}
    runs["package"] = run_worker(ctx, sys.executable, "package", path, "package")
    cache = ctx.workdir / "jax-cache"
    run_worker(ctx, sys.executable, "package", path, "package fill cache", fits=1, cache_dir=cache)
    runs["package, JAX cache"] = run_worker(
        ctx, sys.executable, "package", path, "package cache", cache_dir=cache
    )
    if ctx.pymc_python:
        flags = {"PYTENSOR_FLAGS": f"base_compiledir={ctx.workdir / 'pytensor'}"}
        runs["PyMC, empty cache"] = run_worker(
            ctx, ctx.pymc_python, "pymc", path, "pymc fresh", env=flags
        )
        runs["PyMC, warm cache"] = run_worker(
            ctx, ctx.pymc_python, "pymc", path, "pymc warm", env=flags
        )
    ctx.details[GROUP] = {
        "steps": s.nuts_steps,
        "chains": s.chains,
        "draws": s.draws,
        "warmup": s.warmup,
        "runs": runs,
    }

    settings = f"T={s.nuts_steps}, {s.chains} chains x ({s.warmup} + {s.draws})"
    results = []
    if "PyMC, warm cache" in runs:
        z = agreement(runs["package"]["posterior"][0], runs["PyMC, empty cache"]["posterior"][0])
        results.append(
            Result(GROUP, "posterior agreement, max |mean diff| / MCSE", z, "", "<= 4", "w, eta")
        )
    else:
        results.append(Result(GROUP, "PyMC runs", None, "", note="skipped: no --pymc-python"))
    for name, r in runs.items():
        warm_s = r["fit_seconds"][1]
        results += [
            Result(GROUP, f"{name}: warm fit", warm_s, "s", note=settings),
            Result(GROUP, f"{name}: warm ESS/s", r["min_ess"][1] / warm_s, "ESS/s"),
            Result(
                GROUP, f"{name}: cold process", r["process_wall"], "s", note="python start to exit"
            ),
            Result(GROUP, f"{name}: cold ESS/s", r["min_ess"][0] / r["process_wall"], "ESS/s"),
        ]

    def ratio(a: str, b: str, warm: bool) -> float:
        ra, rb = runs[a], runs[b]
        if warm:
            return (ra["min_ess"][1] / ra["fit_seconds"][1]) / (
                rb["min_ess"][1] / rb["fit_seconds"][1]
            )
        return (ra["min_ess"][0] / ra["process_wall"]) / (rb["min_ess"][0] / rb["process_wall"])

    if "PyMC, warm cache" in runs:
        results += [
            Result(
                GROUP,
                "warm ESS/s ratio, package / PyMC",
                ratio("package", "PyMC, warm cache", True),
                "x",
                RATIO_GOAL,
            ),
            Result(
                GROUP,
                "cold ESS/s ratio, no caches",
                ratio("package", "PyMC, empty cache", False),
                "x",
                RATIO_GOAL,
            ),
            Result(
                GROUP,
                "cold ESS/s ratio, warm caches",
                ratio("package, JAX cache", "PyMC, warm cache", False),
                "x",
                RATIO_GOAL,
            ),
        ]
    return results
