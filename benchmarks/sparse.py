"""Sparse (3.3 Hz) tracker recordings fitted with the decisions between samples summed out.

Simulated walkers (w = 0.5, 0.3, 0.2; η = 30; 4 trials × 300 steps), recorded as a head
tracker would at 3.3 Hz (sway 2.5 cm at 0.9 Hz, 3 mm noise, ±20 % jitter, 1 % lost, no
heading), fitted by :func:`bayes_modirl.workflow.sparse.fit_sparse` with the lattice offset
known (the walker's initial heading) or estimated, and, for comparison, by the exact walks'
and the arc-length encoding's fits with the same method. Prints one line per fit and the
means.

Usage (from the repository root)::

    python benchmarks/sparse.py [--seeds 0,1,2] [--method mle|nuts] [--offsets known,estimated]
        [--steps spline,known,profiled,1.03] [--sigma M | --sigma ALONG,ACROSS] [--sway]
        [--sway-m M] [--action-bias] [--position sample|hidden]
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import warnings
from pathlib import Path

import numpy as np

import bayes_modirl as bm
from bayes_modirl.workflow.cli import _spread
from bayes_modirl.workflow.simulate import tracker_recording
from bayes_modirl.workflow.sparse import SIGMA, fit_sparse, sparse_trials
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.tracker import Tracker

TRUE_W = np.array([0.5, 0.3, 0.2])
TRUE_ETA = 30.0
CFG = WorldConfig()


def _row(name: str, seed: int, eta: float, w: dict) -> dict:
    m = np.array(w["mean"])
    covered = None
    if "hdi_low" in w:
        lo, hi = np.array(w["hdi_low"]), np.array(w["hdi_high"])
        covered = bool(np.all((lo <= TRUE_W) & (TRUE_W <= hi)))
    rms = float(np.sqrt(np.mean((m - TRUE_W) ** 2)))
    print(
        f"{name:10s} seed {seed}: eta {eta:6.2f}  w {np.round(m, 3)}  rms {rms:.3f}"
        f"  covered {covered}",
        flush=True,
    )
    return {"name": name, "eta": eta, "rms": rms, "covered": covered}


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and print the means per fit kind."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--method", default="mle", choices=("mle", "nuts"))
    p.add_argument("--offsets", default="known,estimated")
    p.add_argument(
        "--sigma",
        type=_spread,
        default=None,
        help=f"fixed sigma (m): M or ALONG,ACROSS (default: fit_sparse's, {SIGMA} for "
        "--position sample, inferred for hidden)",
    )
    p.add_argument("--position", default="sample", choices=("sample", "hidden"))
    p.add_argument(
        "--steps",
        default="spline",
        help="step counts: spline (the smoothed path's), known (the walk's), profiled, "
        "or a number (that ratio times the smoothed path's)",
    )
    p.add_argument("--sway-m", type=float, default=0.025, help="the recording's sway (m)")
    p.add_argument("--infer-sigma", dest="sigma", action="store_const", const="infer")
    p.add_argument("--sway", action="store_true", help="estimate the sway first")
    p.add_argument("--action-bias", action="store_true")
    p.add_argument("--rate", type=float, default=3.3)
    args = p.parse_args(argv)
    q = bm.load_qtables()
    rows = []
    for seed in map(int, args.seeds.split(",")):
        study = bm.simulate_study(TRUE_W, TRUE_ETA, n_trials=4, n_steps=300, seed=seed, qtables=q)
        rec = tracker_recording(study, Tracker(rate_hz=args.rate, sway_m=args.sway_m), seed=seed)
        with warnings.catch_warnings(), tempfile.TemporaryDirectory() as tmp:
            warnings.simplefilter("ignore")
            folder = Path(tmp)
            bm.write_study(study, folder)
            rec.to_csv(folder / "rec.csv", index=False)
            arc, _ = bm.encode_files(folder / "rec.csv", folder / "layout.csv")
            for name, steps in (("exact", study.steps), ("arc length", arc)):
                s = (
                    bm.fit(
                        steps,
                        method=args.method,
                        qtables=q,
                        seed=seed,
                        action_bias=args.action_bias,
                    )
                    .fits[0]
                    .summary
                )
                rows.append(_row(name, seed, s["eta"]["mean"], s["weights"]))
            for kind, counts in itertools.product(args.offsets.split(","), args.steps.split(",")):
                offs = list(study.episodes.heading[:, 0]) if kind == "known" else None
                known = [study.episodes.actions.shape[1]] * study.episodes.actions.shape[0]
                if counts not in ("spline", "known", "profiled"):
                    paths = [tr.path_steps for tr in sparse_trials(rec, study.layout, CFG)]
                    known = [max(round(float(counts) * n), 2) for n in paths]
                r = fit_sparse(
                    rec,
                    study.layout,
                    method=args.method,
                    position=args.position,
                    qtables=q,
                    seed=seed,
                    sigma=args.sigma,
                    sway=args.sway,
                    action_bias=args.action_bias,
                    offsets=offs,
                    n_steps=None if counts in ("spline", "profiled") else known,
                    profile_steps=counts == "profiled",
                )
                fit0 = r.fits[0].summary
                name = f"sparse, offsets {kind}, steps {counts}"
                rows.append(_row(name, seed, fit0["eta"]["mean"], fit0["weights"]))
                print(f"  steps per trial {[t['n_steps'] for t in fit0['trials']]}", flush=True)
    print("\n| fit | mean η / 30 | weight RMS | all weights inside 94 % |\n|---|---|---|---|")
    for name in dict.fromkeys(r["name"] for r in rows):
        sel = [r for r in rows if r["name"] == name]
        cov = [r["covered"] for r in sel if r["covered"] is not None]
        share = f"{np.mean(cov):.0%}" if cov else "–"
        print(
            f"| {name} | {np.mean([r['eta'] for r in sel]) / TRUE_ETA:.2f} "
            f"| {np.mean([r['rms'] for r in sel]):.3f} | {share} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
