"""A population over sparse walkers (``fit_sparse(..., hierarchical=True)``) against the
walkers fitted alone, on simulated 3.3 Hz recordings.

Walkers' weights are drawn about (0.5, 0.3, 0.2) (log-normal, sd 0.3 in log w, renormalised),
η = 30, each walking ``--trials`` trials of ``--steps`` model steps, recorded at 3.3 Hz
without sway; every interval starts at its sample, the lattice's offsets and the step counts
known (``position="sample"``), so that a walker takes seconds, not the minutes of the
hidden body. Prints the time of the walkers fitted alone and of the hierarchical fit
(which fits them again, then samples the population), the population's weights and η
against the truth, and the walkers' weight RMS against their own truth alone and pooled
(docs/real_recordings.md, "A population over sparse walkers").

Usage (from the repository root)::

    python benchmarks/sparse_hierarchical.py [--walkers 8] [--trials 2] [--steps 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

import bayes_modirl as bm
from bayes_modirl.workflow.simulate import tracker_recording


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--walkers", type=int, default=8)
    p.add_argument("--trials", type=int, default=2)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    rng = np.random.default_rng(a.seed)
    truth = np.array([0.5, 0.3, 0.2])
    w = np.exp(np.log(truth) + 0.3 * rng.standard_normal((a.walkers, 3)))
    w /= w.sum(1, keepdims=True)
    study = bm.simulate_study(w, 30.0, n_subjects=a.walkers, n_trials=a.trials,
                              n_steps=a.steps, seed=a.seed)  # fmt: skip
    rec = tracker_recording(study, bm.Tracker(rate_hz=3.3, sway_m=0.0, noise_m=0.0), seed=a.seed)
    kw = {
        "method": "laplace", "position": "sample", "sigma": 0.01, "seed": a.seed,
        "offsets": list(study.episodes.heading[:, 0]),
        "n_steps": [a.steps] * (a.walkers * a.trials),
    }  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        start = time.perf_counter()
        alone = bm.fit_sparse(rec, study.layout, **kw)
        t_alone = time.perf_counter() - start
        start = time.perf_counter()
        pooled = bm.fit_sparse(rec, study.layout, hierarchical=True, **kw)
        t_pooled = time.perf_counter() - start
    w_alone = np.array([f.summary["weights"]["mean"] for f in alone.fits])
    w_pooled = np.array([f.summary["weights"]["mean"] for f in pooled.fits[:-1]])
    pop = pooled.fits[-1].summary
    d = pooled.fits[-1].summary["diagnostics"]
    print(json.dumps({
        "walkers": a.walkers, "trials": a.trials, "steps": a.steps, "seed": a.seed,
        "seconds_alone": round(t_alone, 1), "seconds_hierarchical": round(t_pooled, 1),
        "seconds_beyond_alone": round(t_pooled - t_alone, 1),
        "population_weights": np.round(pop["weights"]["mean"], 3).tolist(),
        "population_weights_sd": np.round(pop["weights"]["sd"], 3).tolist(),
        "population_eta": round(pop["eta"]["mean"], 1),
        "walkers_mean_true_weights": np.round(w.mean(0), 3).tolist(),
        "weight_rms_alone": round(float(np.sqrt(np.mean((w_alone - w) ** 2))), 4),
        "weight_rms_pooled": round(float(np.sqrt(np.mean((w_pooled - w) ** 2))), 4),
        "r_hat_max": d["r_hat_max"], "divergences": d["divergences"],
    }))  # fmt: skip


if __name__ == "__main__":
    main()
