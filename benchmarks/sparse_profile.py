"""Where the time of one `fit_sparse` goes: candidate sequences, arrays, optimisations,
likelihood profiles, the filter, the Laplace draws, the held-out folds, and compilation.

One walker of ``--trials`` × ``--steps`` model steps recorded at 3.3 Hz, fitted with the
defaults (the body and gait hidden, Laplace draws), under :mod:`cProfile` and with JAX's
compilation events counted (``jax.monitoring``). Prints each stage's cumulative wall time
(stages nest: the profiles call the candidates and the arrays) and the share of the whole
fit spent compiling. Figures in docs/performance.md ("Where a sparse fit's time goes").

    python -m benchmarks.sparse_profile [--trials 4] [--steps 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
import warnings

import bayes_modirl as bm
from bayes_modirl.workflow.simulate import tracker_recording
from benchmarks.measure import CompileCounter

#: (label, module path suffix, function name) of the stages reported.
STAGES = [
    ("candidate sequences (world)", "world/sparse.py", "candidate_sequences"),
    ("likelihood arrays", "inference/sparse_trial.py", "walker_arrays"),
    ("maximum-likelihood fits", "inference/latent.py", "fit_latent_map"),
    ("likelihood at a point (profiles)", "inference/latent.py", "log_likelihood_at"),
    ("offset and step profiles", "inference/sparse_profiles.py", "profile"),
    ("gait frequency", "inference/sparse_profiles.py", "gait_frequency"),
    ("speed profile", "inference/sparse_profiles.py", "profile_speed"),
    ("speed refits", "inference/sparse_profiles.py", "refit_speed"),
    ("body filter", "inference/tracking.py", "filtered_body"),
    ("offset mixture", "inference/sparse_profiles.py", "offset_mixture"),
    ("reach check", "inference/sparse_reach.py", "check_reach"),
    ("held-out folds", "inference/sparse_heldout.py", "heldout_by_trial"),
    ("Laplace draws", "inference/latent.py", "laplace_draws"),
]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    q = bm.load_qtables()
    study = bm.simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=args.trials, n_steps=args.steps,
                              seed=args.seed, qtables=q)  # fmt: skip
    rec = tracker_recording(study, bm.Tracker(rate_hz=3.3), seed=args.seed)
    profiler = cProfile.Profile()
    start = time.perf_counter()
    with warnings.catch_warnings(), CompileCounter() as compiles:
        warnings.simplefilter("ignore")
        profiler.enable()
        fit = bm.fit_sparse(rec, study.layout, qtables=q, seed=args.seed)
        profiler.disable()
    total = time.perf_counter() - start
    stats = pstats.Stats(profiler).stats
    print(f"one walker, {args.trials} trials x {args.steps} steps at 3.3 Hz: {total:.1f} s "
          f"({len(fit.fits)} fitted)\n")  # fmt: skip
    print("| stage | calls | seconds (cumulative) | share |\n|---|---|---|---|")
    for label, path, name in STAGES:
        found = [v for k, v in stats.items() if k[0].endswith(path) and k[2] == name]
        calls = sum(v[1] for v in found)
        seconds = sum(v[3] for v in found)
        print(f"| {label} | {calls} | {seconds:.1f} | {seconds / total:.0%} |")
    name, count = compiles.heaviest()
    print(
        f"| compiling (XLA): {compiles.total} programs; heaviest {name}, {count} times | "
        f"{compiles.total} | {compiles.seconds:.1f} | {compiles.seconds / total:.0%} |"
    )


if __name__ == "__main__":
    main()
