"""PSIS-LOO of the action bias on tracker-like recordings of a walker without a preference.

The simulated walker (w = 0.5, 0.3, 0.2; η = 30; 4 × 300 steps) is recorded at 3.3 Hz as a
head tracker would, encoded with the default 0.133 m steps and with one model step per
sample (0.393 m), and fitted with NUTS (η free) with and without ``action_bias``; the
pointwise log-likelihood is summed per trial for LOO. docs/real_recordings.md holds the table.

Usage (from the repository root)::

    python benchmarks/tracker_loo.py [--seeds 3,5]
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import arviz as az

import bayes_modirl as bm


def main(argv: list[str] | None = None) -> int:
    """Print the log scores and the LOO difference per seed and encoding."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="3,5")
    p.add_argument("--rate", type=float, default=3.3)
    args = p.parse_args(argv)
    worlds = {"0.133 m": bm.WorldConfig(), "0.393 m": bm.WorldConfig(step_length=0.393)}
    tables = {k: bm.load_qtables(c) for k, c in worlds.items()}
    for seed in map(int, args.seeds.split(",")):
        st = bm.simulate_study([0.5, 0.3, 0.2], 30, n_trials=4, n_steps=300, seed=seed)
        rec = bm.tracker_recording(st, bm.Tracker(rate_hz=args.rate), seed=seed)
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            bm.write_study(st, folder)
            rec.to_csv(folder / "trajectories.csv", index=False)
            for label, cfg in worlds.items():
                steps, _ = bm.encode_files(folder / "trajectories.csv", folder / "layout.csv", cfg)
                trial = (steps["subject"] + ":" + steps["trial"]).to_numpy()
                by_trial = {}
                for on in (True, False):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        res = bm.fit(steps, qtables=tables[label], action_bias=on, seed=0,
                                     draws=500, warmup=500, chains=2)  # fmt: skip
                    fq = res.fits[0].summary["fit_quality"]
                    name = "bias" if on else "none"
                    by_trial[name] = bm.log_likelihood_by_trial(res.fits[0].datatree, trial)
                    print(f"seed {seed}, {label}, {name}: log score "
                          f"{fq['log_score_per_step']:.3f}, frequencies "
                          f"{fq['marginal_log_score']:.3f}")  # fmt: skip
                cmp = az.compare(by_trial).loc["none"]
                ahead, se = -cmp["elpd_diff"], cmp["dse"]
                print(f"seed {seed}, {label}: the bias model ahead by {ahead:.0f} ± {se:.0f} nats")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
