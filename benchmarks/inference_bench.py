"""Benchmark of the inference layer: fit times, ESS per second, Gridwalk steps per second.

Run from the repository root::

    .venv/bin/python benchmarks/inference_bench.py [--steps 1200] [--cache-dir DIR]

For each estimator the script fits synthetic data (unit-Q-like features, actions from the
joint softmax with w = (0.5, 0.3, 0.2) and eta = 20) three times with arrays of the same
shape but new data: the first fit ("cold") includes JAX compilation, the next two ("warm")
reuse the compiled code. It prints one table row per estimator:

- cold s, warm s: wall-clock time of a whole ``fit_arrays`` call (sampling, pointwise
  log-likelihood, posterior predictive, DataTree, summary), first call and mean of the
  warm calls;
- sampler s: the same, warm, without the log-likelihood and posterior-predictive groups;
- ESS bulk min: smallest bulk ESS over the weights (and a free eta), warm fits;
- ESS/s fit, ESS/s sampler: that ESS divided by the warm times;
- steps/s: Gridwalk transitions per second over all chains (from "sampler s", which also
  includes tabulating the grid's log posterior).

With ``--cache-dir`` JAX's persistent compilation cache is used, so a second run of the
script shows the cold time a CLI process gets with a warm disk cache.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

t_import = time.perf_counter()
import jax  # noqa: E402
import numpy as np  # noqa: E402

import bayes_modirl.inference as bi  # noqa: E402

IMPORT_SECONDS = time.perf_counter() - t_import
W_TRUE = np.array([0.5, 0.3, 0.2])
ETA = 20.0


def synthetic(seed: int, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit-Q-like features (T, 3, 5) and actions from the joint softmax."""
    rng = np.random.default_rng(seed)
    headings = np.deg2rad(np.linspace(-30, 30, 5))
    preferred = rng.uniform(-np.pi / 3, np.pi / 3, size=(n_steps, 3))
    bump = np.exp(-0.5 * ((headings - preferred[..., None]) / np.deg2rad(30)) ** 2)
    spreads = np.array([0.4, 0.2, 0.45])[:, None]
    F = rng.uniform(0.5, 5.0, size=(n_steps, 3, 1)) + spreads * bump
    actions = np.asarray(bi.simulate_actions(jax.random.key(seed), F, W_TRUE, ETA))
    return F, actions


def timed(fit: Callable[[int], bi.FitResult], seeds: tuple[int, ...]) -> tuple[float, float, list]:
    """Cold time of the first seed, mean warm time and the results of the other seeds."""
    start = time.perf_counter()
    fit(seeds[0])
    cold = time.perf_counter() - start
    seconds, results = [], []
    for seed in seeds[1:]:
        start = time.perf_counter()
        results.append(fit(seed))
        seconds.append(time.perf_counter() - start)
    return cold, float(np.mean(seconds)), results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1200, help="steps T per data set")
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--draws", type=int, default=1000, help="NUTS draws per chain")
    parser.add_argument("--warmup", type=int, default=500, help="NUTS warm-up per chain")
    parser.add_argument("--gw-draws", type=int, default=5000, help="Gridwalk draws per chain")
    parser.add_argument("--gw-warmup", type=int, default=1000, help="Gridwalk burn-in")
    parser.add_argument("--delta", type=float, default=0.05, help="Gridwalk grid step")
    parser.add_argument("--cache-dir", help="use JAX's persistent compilation cache here")
    args = parser.parse_args()
    if args.cache_dir:
        bi.enable_compilation_cache(args.cache_dir)

    data = {seed: synthetic(seed, args.steps) for seed in (0, 1, 2)}
    nuts = {"method": "nuts", "draws": args.draws, "warmup": args.warmup, "chains": args.chains}
    grid = {
        "method": "gridwalk",
        "eta": ETA,
        "delta": args.delta,
        "draws": args.gw_draws,
        "warmup": args.gw_warmup,
        "chains": args.chains,
    }
    rows = {
        "nuts, eta free": nuts,
        "nuts, eta fixed": {**nuts, "eta": ETA},
        "gridwalk neighbour": {**grid, "proposal": "neighbour"},
        "gridwalk uniform": {**grid, "proposal": "uniform"},
        "mle, eta free": {"method": "mle"},
        "mle, eta fixed": {"method": "mle", "eta": ETA},
        "paper-ml (Eq. 20)": {"method": "paper-ml", "eta": ETA},
        "paper-rml (Eq. 24)": {"method": "paper-rml", "eta": ETA},
    }

    print(
        f"# T = {args.steps} steps, N = 3 modules, A = 5 actions, {args.chains} chains; "
        f"NUTS {args.warmup} + {args.draws}, Gridwalk {args.gw_warmup} + {args.gw_draws} "
        f"per chain, delta = {args.delta}"
    )
    print(
        f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"jax {jax.__version__} on {jax.devices()[0].platform}, import {IMPORT_SECONDS:.1f} s"
        + (f", compilation cache {args.cache_dir}" if args.cache_dir else "")
    )
    columns = {
        "estimator": 20,
        "cold s": 7,
        "warm s": 7,
        "sampler s": 10,
        "ESS bulk min": 13,
        "ESS/s fit": 10,
        "ESS/s sampler": 14,
        "steps/s": 11,
    }
    print(
        " ".join(f"{c:<{w}}" if i == 0 else f"{c:>{w}}" for i, (c, w) in enumerate(columns.items()))
    )
    print("-" * (sum(columns.values()) + len(columns) - 1))
    for name, options in rows.items():
        cold, warm, results = timed(
            lambda s, o=options: bi.fit_arrays(*data[s], seed=s, **o), (0, 1, 2)
        )
        cells = [name, f"{cold:.2f}", f"{warm:.2f}", "", "", "", "", ""]
        if options["method"] in ("nuts", "gridwalk"):
            bare = {**options, "log_likelihood": False, "posterior_predictive": False}
            _, sampler, _ = timed(lambda s, o=bare: bi.fit_arrays(*data[s], seed=s, **o), (0, 1, 2))
            ess = float(np.mean([r.summary["diagnostics"]["ess_bulk_min"] for r in results]))
            cells[3:7] = [
                f"{sampler:.2f}",
                f"{ess:.0f}",
                f"{ess / warm:,.0f}",
                f"{ess / sampler:,.0f}",
            ]
            if options["method"] == "gridwalk":
                steps = options["chains"] * (options["draws"] + options["warmup"])
                cells[7] = f"{steps / sampler:,.0f}"
        print(
            " ".join(
                f"{c:<{w}}" if i == 0 else f"{c:>{w}}"
                for i, (c, w) in enumerate(zip(cells, columns.values(), strict=True))
            )
        )


if __name__ == "__main__":
    main()
