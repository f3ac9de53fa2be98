"""Sparse fits on recordings with the real VR recordings' features, walked and fitted with
the action sets asked for.

The walkers (4 trials × 130 model steps, w = 0.02, 0.03, 0.95: the path alone, near the
simplex's boundary) walk slowly (0.2 s per 0.133 m step: 0.67 m/s, samples 0.2 m apart at
3.3 Hz) with a 0.5 Hz gait (sway 2.5 cm, 3 mm noise, ±20 % jitter, 1 % lost), and turn by
the walked action set; `fit_sparse` (Laplace, the default; or ``--method mle``) fits them
with the fitted action set. A walker the fitted actions cannot explain is reported, not
fitted. Prints one line per case (docs/real_recordings.md, "Recordings the world's actions
cannot reach").

Usage (from the repository root)::

    python benchmarks/sparse_real_features.py [--cases wide-default,wide-wide,...]
        [--method laplace|mle] [--seed 0]

Cases ``WALKED-FITTED`` with ``default`` (±15°, ±30°), ``wide`` (±25°, ±50°), ``wider``
(±30°, ±60°) and ``widest`` (±37.5°, ±75°); η = 7 for ``wide`` walkers, 3 for ``wider``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import bayes_modirl as bm
from bayes_modirl.errors import FitError
from bayes_modirl.workflow.simulate import tracker_recording
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.qtables import load_qtables

TURNS = {
    "default": (-30, -15, 0, 15, 30),
    "wide": (-50, -25, 0, 25, 50),
    "wider": (-60, -30, 0, 30, 60),
    "widest": (-75, -37.5, 0, 37.5, 75),
}
ETA = {"wide": 7.0, "wider": 3.0, "default": 7.0, "widest": 3.0}
WEIGHTS = [0.02, 0.03, 0.95]


def run(case: str, method: str, seed: int) -> dict:
    """One walker walked with the first action set of ``case``, fitted with the second."""
    walked, fitted = case.split("-")
    q_walk = load_qtables(WorldConfig(turns_deg=TURNS[walked]))
    study = bm.simulate_study(WEIGHTS, ETA[walked], n_trials=4, n_steps=130, seed=seed,
                              qtables=q_walk)  # fmt: skip
    rec = tracker_recording(study, bm.Tracker(rate_hz=3.3, sway_hz=0.5), seed=seed,
                            step_seconds=0.2)  # fmt: skip
    start = time.perf_counter()
    row = {"case": case, "eta_true": ETA[walked], "seed": seed}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit = bm.fit_sparse(rec, study.layout, method=method, seed=seed,
                                world=WorldConfig(turns_deg=TURNS[fitted]))  # fmt: skip
    except FitError as e:
        return row | {"fitted": False, "error": str(e), "seconds": time.perf_counter() - start}
    f = fit.fits[0].summary
    return row | {
        "fitted": True,
        "weights": [round(v, 3) for v in f["weights"]["mean"]],
        "eta": round(f["eta"]["mean"], 2),
        "sigma_m": round(float(f["sigma"]["mean"]), 4),
        "ll_per_interval": round(f["log_likelihood"] / f["n_intervals"], 2),
        "unreached": [round(t["unreached"], 3) for t in f["trials"]],
        "warnings": f["diagnostics"]["warnings"],
        "seconds": round(time.perf_counter() - start, 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", default="wide-default,wide-wide,wider-default,wider-widest")
    p.add_argument("--method", default="laplace", choices=["laplace", "mle"])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    for case in args.cases.split(","):
        print(json.dumps(run(case, args.method, args.seed)), flush=True)


if __name__ == "__main__":
    main()
