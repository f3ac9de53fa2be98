"""Recovery from tracker-like recordings: how the encoder copes with real sampling.

Simulated walkers (w = 0.5, 0.3, 0.2; η = 30; 4 trials × 300 steps) are recorded as a head
tracker would (:class:`bayes_modirl.world.tracker.Tracker`: gait sway 2.5 cm at 0.9 Hz,
3 mm noise, ±20 % timing jitter, 1 % lost samples, no heading) at each rate, encoded with
``encode``'s settings and fitted with NUTS (η free; with the action bias, the default, or
without it, ``--no-action-bias``). Per rate it reports the share of fits
whose 94 % intervals hold every true weight, the weight RMS error, the mean η relative to
the truth, and the share of encoded steps that go straight.

Usage (from the repository root)::

    python benchmarks/tracker.py [--seeds 10] [--first-seed 0] [--rates exact,90,3.3]
        [--seed-list 3,5] [--no-action-bias] [--sparse [--sparse-method laplace|nuts]
        [--position hidden|sample] [--sway] [--sigma M] [--profile-steps]]
        [--out out/tracker.json]

``--sparse`` fits the recordings that are sparser than the model's steps (3.3 Hz) with
:func:`bayes_modirl.fit_sparse` (the decisions between samples summed out) instead of
encoding them.

docs/real_recordings.md holds the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import bayes_modirl as bm
from bayes_modirl.workflow.simulate import STEP_SECONDS, tracker_recording
from bayes_modirl.world.tracker import Tracker

TRUE_W = np.array([0.5, 0.3, 0.2])
TRUE_ETA = 30.0


def run(rate: str, seed: int, q: bm.QTables, nuts: dict, sparse: dict | None = None) -> dict:
    """One simulated study, recorded at ``rate`` (or exactly), encoded and fitted.

    With ``sparse`` (options of :func:`~bayes_modirl.workflow.sparse.fit_sparse`),
    recordings of fewer samples than model steps are fitted by it instead of being encoded.
    """
    study = bm.simulate_study(TRUE_W, TRUE_ETA, n_trials=4, n_steps=300, seed=seed, qtables=q)
    if sparse is not None and rate != "exact" and float(rate) * STEP_SECONDS < 1:
        rec = tracker_recording(study, Tracker(rate_hz=float(rate)), seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fits = bm.fit_sparse(rec, study.layout, qtables=q, seed=seed, **nuts, **sparse)
        res = fits.fits[0].summary
        return _row(rate, seed, res, n_steps=res["n_steps"], straight=float("nan"))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        bm.write_study(study, folder)
        if rate != "exact":
            rec = tracker_recording(study, Tracker(rate_hz=float(rate)), seed=seed)
            rec.to_csv(folder / "trajectories.csv", index=False)
        steps, _ = bm.encode_files(folder / "trajectories.csv", folder / "layout.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = bm.fit(steps, qtables=q, seed=seed, **nuts).fits[0].summary
    straight = float(np.mean(steps["action"] == q.config.turns_deg.index(0.0)))
    return _row(rate, seed, res, n_steps=len(steps), straight=straight)


def _row(rate: str, seed: int, res: dict, *, n_steps: int, straight: float) -> dict:
    w = res["weights"]
    lo, hi, mean = (np.array(w[k]) for k in ("hdi_low", "hdi_high", "mean"))
    return {
        "rate": rate,
        "seed": seed,
        "steps": n_steps,
        "covered": bool(np.all((lo <= TRUE_W) & (TRUE_W <= hi))),
        "rms": float(np.sqrt(np.mean((mean - TRUE_W) ** 2))),
        "eta": res["eta"]["mean"],
        "weights": mean.tolist(),
        "sd": list(w["sd"]),
        "straight": straight,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the recovery study and print a Markdown table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument(
        "--sparse",
        action="store_true",
        help="fit recordings sparser than the model's steps with bm.fit_sparse",
    )
    p.add_argument(
        "--sway",
        action="store_true",
        help="with --sparse: the sinusoidal sway estimated, sigma inferred (position='sample')",
    )
    p.add_argument(
        "--sigma",
        type=float,
        default=None,
        help="with --sparse: fit_sparse's fixed sigma (m; default its own)",
    )
    p.add_argument(
        "--profile-steps",
        action="store_true",
        help="with --sparse: profile the walker's step ratio (fit_sparse(profile_steps=True))",
    )
    p.add_argument(
        "--sparse-method",
        default=None,
        choices=("laplace", "nuts"),
        help="with --sparse: fit_sparse's method (default its own, laplace)",
    )
    p.add_argument(
        "--position",
        default=None,
        choices=("hidden", "sample"),
        help="with --sparse: fit_sparse's position (default its own, hidden)",
    )
    p.add_argument("--seed-list", default=None, help="comma-separated seeds (overrides --seeds)")
    p.add_argument("--rates", default="exact,90,3.3")
    p.add_argument("--draws", type=int, default=500)
    p.add_argument("--no-action-bias", dest="action_bias", action="store_false")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    q = bm.load_qtables()
    nuts = {"draws": args.draws, "warmup": args.draws, "chains": 2, "action_bias": args.action_bias}
    seeds = (
        [int(x) for x in args.seed_list.split(",")]
        if args.seed_list
        else list(range(args.first_seed, args.first_seed + args.seeds))
    )
    rows = []
    start = time.perf_counter()
    for rate in args.rates.split(","):
        for seed in seeds:
            sparse = (
                ({"sway": True, "sigma": "infer", "position": "sample"} if args.sway else {})
                if args.sparse
                else None
            )
            for key in ("sparse_method", "position"):
                if sparse is not None and getattr(args, key) is not None:
                    sparse[key.removeprefix("sparse_")] = getattr(args, key)
            if sparse is not None and args.sigma is not None:
                sparse["sigma"] = args.sigma
            if sparse is not None and args.profile_steps:
                sparse["profile_steps"] = True
            rows.append(run(rate, seed, q, nuts, sparse=sparse))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print("| recording | fits | all weights inside 94 % | weight RMS | mean η / 30 | "
          "straight steps |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for rate in args.rates.split(","):
        r = [x for x in rows if x["rate"] == rate]
        label = "exact (one sample per step, heading given)" if rate == "exact" else f"{rate} Hz"
        print(
            f"| {label} | {len(r)} | {np.mean([x['covered'] for x in r]):.0%} | "
            f"{np.sqrt(np.mean([x['rms'] ** 2 for x in r])):.3f} | "
            f"{np.mean([x['eta'] for x in r]) / TRUE_ETA:.2f} | "
            f"{np.mean([x['straight'] for x in r]):.0%} |"
        )
    print(f"\n{time.perf_counter() - start:.0f} s", file=sys.stderr)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
