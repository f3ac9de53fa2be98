"""Held-out fit quality (k-fold by trial) of `fit` and `fit_sparse` on two kinds of walker.

A walker led by the modules (w = 0.5, 0.3, 0.2, η = 30) and one that keeps to its own
action preferences (η = 0.3, action bias 1, 0, 1.5, 0, -2.5 nats), each three trials of
``--steps`` model steps recorded at 3.3 Hz (sway 2.5 cm at 0.9 Hz, 3 mm noise), fitted by
`bm.fit_sparse` with its defaults (the body and gait hidden, Laplace draws), and their exact
steps fitted by `bm.fit` (maximum likelihood). Prints the in-sample and held-out log scores
(per sample interval for the recordings, per step for the exact steps) of the model, the
preferences alone and uniform actions, the held-out difference with its standard error,
and whether the fit warned. Figures in docs/real_recordings.md ("Held-out fit quality").

    python benchmarks/sparse_heldout.py [--steps 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import time
import warnings

import bayes_modirl as bm
from bayes_modirl.workflow.simulate import tracker_recording

WALKERS = {
    "modules": {"weights": [0.5, 0.3, 0.2], "eta": 30.0, "action_bias": None},
    "preferences": {"weights": [0.5, 0.3, 0.2], "eta": 0.3, "action_bias": [1, 0, 1.5, 0, -2.5]},
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    q = bm.load_qtables()
    print(
        "| walker | in-sample: model / preferences / uniform | held-out: model / "
        "preferences / uniform | difference ± se | warned | seconds |"
    )
    print("|---|---|---|---|---|---|")
    for name, truth in WALKERS.items():
        study = bm.simulate_study(truth["weights"], truth["eta"], n_trials=3,
                                  n_steps=args.steps, seed=args.seed, qtables=q,
                                  action_bias=truth["action_bias"])  # fmt: skip
        rec = tracker_recording(study, bm.Tracker(rate_hz=3.3), seed=args.seed)
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit = bm.fit_sparse(rec, study.layout, qtables=q, seed=args.seed)
        seconds = time.perf_counter() - start
        s = fit.fits[0].summary
        fq = s["fit_quality"]
        sample = (fq["log_score_per_interval"], fq["bias_only_log_score_per_interval"],
                  fq["uniform_log_score_per_interval"])  # fmt: skip
        _row(f"{name}, 3.3 Hz recording (fit-sparse)", sample, s, seconds)
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exact = bm.fit(study.steps, method="mle", qtables=q).fits[0].summary
        fq = exact["fit_quality"]
        sample = (fq["log_score_per_step"], fq["marginal_log_score"], fq["uniform_log_score"])
        _row(f"{name}, exact steps (fit, mle)", sample, exact, time.perf_counter() - start)


def _row(name: str, sample: tuple, s: dict, seconds: float) -> None:
    held = s["fit_quality"]["heldout"]
    warned = any("held-out" in w for w in s["diagnostics"]["warnings"])
    print(
        f"| {name} | {' / '.join(f'{v:.3f}' for v in sample)} | "
        f"{held['log_score_per_step']:.3f} / {held['bias_only_log_score_per_step']:.3f} / "
        f"{held['uniform_log_score']:.3f} | {held['difference']:+.3f} ± "
        f"{held['difference_se']:.3f} | {warned} | {seconds:.0f} |",
        flush=True,
    )


if __name__ == "__main__":
    main()
