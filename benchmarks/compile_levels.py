"""What XLA's LLVM optimisation level does to a cold NUTS fit: compile time against run time.

Each run is a fresh process with an empty compilation cache (a cold start) that fits one
simulated walker (``--trials`` × ``--steps`` steps, weights 0.5/0.3/0.2, η = 30) with
``fit``'s defaults (NUTS, η free, the action bias, 4 chains of 1,000 + 1,000), under
``XLA_FLAGS=--xla_backend_optimization_level=L`` for each level given (``default``: no
flag, XLA's own level). The levels alternate, ``--repeat`` times each, so that the machine's drift
falls on all of them. Prints per run: the fit's wall time, the seconds XLA spent compiling
(``jax.monitoring``), the rest (sampling, fit quality, the DataTree), the whole process,
the posterior mean weights and the smallest bulk ESS. Figures in docs/performance.md
("Compiling").

    python -m benchmarks.compile_levels [--levels default 2 1 0] [--repeat 2]
        [--trials 4] [--steps 300]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

#: The fit run in each child process; prints one JSON line.
CHILD = """
import json, sys, time
t0 = time.perf_counter()
import bayes_modirl as bm
from bayes_modirl.workflow.simulate import simulate_study
from benchmarks.measure import CompileCounter
q = bm.load_qtables()
trials, steps = int(sys.argv[1]), int(sys.argv[2])
study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=trials, n_steps=steps, seed=1, qtables=q)
with CompileCounter() as compiles:
    start = time.perf_counter()
    s = bm.fit(study.steps, qtables=q, seed=0, progress=False).fits[0].summary
    fit = time.perf_counter() - start
print(json.dumps({"fit_s": fit, "compile_s": compiles.seconds,
                  "process_s": time.perf_counter() - t0, "w": s["weights"]["mean"],
                  "ess_bulk_min": s["diagnostics"]["ess_bulk_min"]}))
"""


def run_once(level: str, trials: int, steps: int) -> dict:
    """One cold fit in a child process at XLA optimisation level ``level`` (``"default"``:
    XLA's own)."""
    with tempfile.TemporaryDirectory(prefix="bayes-modirl-levels-") as cache:
        env = {
            **os.environ,
            "XLA_FLAGS": "" if level == "default" else f"--xla_backend_optimization_level={level}",
            "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu"),
            "BAYES_MODIRL_CACHE": cache,  # Q-tables and compiled programs: a cold start
            "JAX_COMPILATION_CACHE_DIR": os.path.join(cache, "jax"),
        }
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(trials), str(steps)],
            env=env, capture_output=True, text=True, check=True,
        )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", nargs="+", default=["default", "2", "1", "0"])
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args(argv)
    print("| level | fit (s) | compiling (s) | rest (s) | process (s) | weights | min bulk ESS |")
    print("| ---: | ---: | ---: | ---: | ---: | --- | ---: |")
    for _ in range(args.repeat):
        for level in args.levels:
            r = run_once(level, args.trials, args.steps)
            w = ", ".join(f"{x:.3f}" for x in r["w"])
            print(
                f"| {level} | {r['fit_s']:.1f} | {r['compile_s']:.1f} | "
                f"{r['fit_s'] - r['compile_s']:.1f} | {r['process_s']:.1f} | {w} | "
                f"{r['ess_bulk_min']:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
