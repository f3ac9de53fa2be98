"""Where the time of one `fit_sparse` goes: candidate sequences, arrays, optimisations,
likelihood profiles, the filter, the Laplace draws, the held-out folds, and compilation.

One walker of ``--trials`` × ``--steps`` model steps recorded at 3.3 Hz, fitted with the
defaults (the body and gait hidden, Laplace draws), under :mod:`cProfile` and with JAX's
compilation events counted (``jax.monitoring``). Prints each stage's cumulative wall time
(stages nest: the profiles call the candidates and the arrays) and the share of the whole
fit spent compiling; then ``fit`` (NUTS, η free) on the walker's exact steps, timed in the
same process, for the ratio. Figures in docs/performance.md ("Where a sparse fit's time
goes").

    python -m benchmarks.sparse_profile [--trials 4] [--steps 300] [--seed 0] [--unpadded]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
import warnings

import bayes_modirl as bm
from bayes_modirl.errors import FitError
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
    p.add_argument(
        "--unpadded",
        action="store_true",
        help="leave the arrays of every interval started at its sample unpadded (as "
        "before latent.padded), to measure what the padding saves",
    )
    args = p.parse_args()
    if args.unpadded:
        import bayes_modirl.inference.latent as latent

        latent.padded = lambda arrays: arrays
    q = bm.load_qtables()
    study = bm.simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=args.trials, n_steps=args.steps,
                              seed=args.seed, qtables=q)  # fmt: skip
    rec = tracker_recording(study, bm.Tracker(rate_hz=3.3), seed=args.seed)
    profiler = cProfile.Profile()
    start = time.perf_counter()
    with warnings.catch_warnings(), CompileCounter() as compiles:
        warnings.simplefilter("ignore")
        profiler.enable()
        try:
            fitted = len(bm.fit_sparse(rec, study.layout, qtables=q, seed=args.seed).fits)
        except FitError as e:  # the time until the walker is reported counts as well
            fitted, reason = 0, str(e)
        profiler.disable()
    total = time.perf_counter() - start
    stats = pstats.Stats(profiler).stats
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bm.fit(study.steps, qtables=q, seed=args.seed)  # NUTS, η free, the exact steps
    dense = time.perf_counter() - start
    print(f"one walker, {args.trials} trials x {args.steps} steps at 3.3 Hz: fit_sparse "
          f"{total:.1f} s ({fitted} fitted); fit (NUTS, eta free) on the exact steps "
          f"{dense:.1f} s, in this process after it: {total / dense:.1f} x\n")  # fmt: skip
    print("| stage | calls | seconds (cumulative) | share |\n|---|---|---|---|")
    for label, path, name in STAGES:
        found = [v for k, v in stats.items() if k[0].endswith(path) and k[2] == name]
        calls = sum(v[1] for v in found)
        seconds = sum(v[3] for v in found)
        print(f"| {label} | {calls} | {seconds:.1f} | {seconds / total:.0%} |")
    if not fitted:
        print(f"\nnot fitted: {reason}")
    name, count = compiles.heaviest()
    print(
        f"| compiling (XLA): {compiles.total} programs; heaviest {name}, {count} times | "
        f"{compiles.total} | {compiles.seconds:.1f} | {compiles.seconds / total:.0%} |"
    )


if __name__ == "__main__":
    main()
