"""Recovery of free discount factors, bias of a wrongly fixed γ, and PSIS-LOO between them.

Walkers with γ = (0.6, 0.95, 0.8) (target, obstacle, walkway), w = (0.5, 0.3, 0.2) and
η = 30 walk 4 trials of 300 steps; each seed is fitted by NUTS (η fixed at its true 30, or free)
with γ free and with γ fixed at the default 0.9, and the two are compared by PSIS-LOO
leaving out whole trials (:func:`bayes_modirl.compare_gamma`). Printed per seed: whether each
weight and each γ lies in its 94 % HDI, the ratio of the obstacle's posterior sd of γ to its
prior's, the fixed-γ fit's weight errors, and the LOO difference; then the totals.

Run: ``python -m benchmarks.gamma_study [--seeds 10] [--draws 1000] [--warmup 500]
[--eta free]``
(about 30 s per seed on two cores). ``tests/workflow/test_gamma_study.py`` runs one seed.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import arviz_stats
import numpy as np

import bayes_modirl as bm

TRUE_GAMMA = (0.6, 0.95, 0.8)
TRUE_W = (0.5, 0.3, 0.2)
ETA = 30.0
CI_PROB = 0.94


def _interval(tree: Any, name: str) -> np.ndarray:
    """94 % HDI of a posterior vector, shape (N, 2)."""
    hdi = arviz_stats.hdi(tree, prob=CI_PROB, var_names=[name])[name]
    return np.stack([hdi.sel(ci_bound="lower").values, hdi.sel(ci_bound="upper").values], axis=-1)


def run_seed(
    seed: int, *, draws: int = 1000, warmup: int = 500, chains: int = 4, eta: float | None = ETA
) -> dict:
    """One simulated study, its free- and fixed-γ fits and their LOO comparison.

    Returns
    -------
    dict
        ``w_in`` and ``gamma_in`` (N,) bool (truth inside the 94 % HDI of the free-γ fit),
        ``w_free`` and ``gamma_mean`` / ``gamma_sd`` (N,), ``obstacle_sd_ratio``,
        ``w_fixed`` (N,) (posterior means with γ = 0.9), ``loo_best``, ``elpd_diff`` and
        ``dse`` (of the worse model), ``weak`` (modules warned as weakly identified).
    """
    world = bm.WorldConfig().with_gamma(TRUE_GAMMA)
    study = bm.simulate_study(TRUE_W, ETA, n_trials=4, n_steps=300, seed=seed, config=world)
    qtables = bm.load_qtables(world)
    table, fits = bm.compare_gamma(
        study.steps,
        qtables,
        {"gamma 0.9": 0.9, "free gamma": "free"},
        eta=eta,
        seed=seed,
        draws=draws,
        warmup=warmup,
        chains=chains,
    )
    free, fixed = fits["free gamma"], fits["gamma 0.9"]
    post = free["posterior"].dataset
    w_hdi, g_hdi = _interval(free, "w"), _interval(free, "gamma")
    gamma_sd = post["gamma"].std(("chain", "draw")).values
    prior_sd = (0.99 - 0.5) / np.sqrt(12)
    w, g = np.asarray(TRUE_W), np.asarray(TRUE_GAMMA)
    worse = table.index[-1]
    return {
        "seed": seed,
        "w_in": ((w_hdi[:, 0] <= w) & (w <= w_hdi[:, 1])).tolist(),
        "gamma_in": ((g_hdi[:, 0] <= g) & (g <= g_hdi[:, 1])).tolist(),
        "w_free": post["w"].mean(("chain", "draw")).values.tolist(),
        "gamma_mean": post["gamma"].mean(("chain", "draw")).values.tolist(),
        "gamma_sd": gamma_sd.tolist(),
        "obstacle_sd_ratio": float(gamma_sd[1] / prior_sd),
        "weak": [m for m, sd in zip(qtables.modules, gamma_sd, strict=True) if sd > 0.5 * prior_sd],
        "w_fixed": fixed["posterior"].dataset["w"].mean(("chain", "draw")).values.tolist(),
        "loo_best": str(table.index[0]),
        "elpd_diff": float(table.loc[worse, "elpd_diff"]),
        "dse": float(table.loc[worse, "dse"]),
    }


def main(argv: list[str] | None = None) -> None:
    """Run the study over seeds and print one JSON line per seed, then the totals."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--draws", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=500)
    p.add_argument("--eta", default=str(ETA), help="fixed eta of the fits, or 'free'")
    args = p.parse_args(argv)
    eta = None if args.eta == "free" else float(args.eta)
    rows = []
    for seed in range(args.seeds):
        r = run_seed(seed, draws=args.draws, warmup=args.warmup, eta=eta)
        rows.append(r)
        print(json.dumps(r), flush=True)
    w_in = np.array([r["w_in"] for r in rows]).sum(axis=0)
    g_in = np.array([r["gamma_in"] for r in rows]).sum(axis=0)
    bias = np.array([r["w_fixed"] for r in rows]).mean(axis=0) - np.asarray(TRUE_W)
    print(f"weights in their 94 % HDI (target, obstacle, walkway): {w_in.tolist()} of {len(rows)}")
    print(f"gamma in its 94 % HDI (target, obstacle, walkway): {g_in.tolist()} of {len(rows)}")
    print(
        "obstacle gamma posterior sd / prior sd: "
        f"{np.mean([r['obstacle_sd_ratio'] for r in rows]):.2f} (mean); warned weak in "
        f"{sum('obstacle' in r['weak'] for r in rows)} of {len(rows)}"
    )
    print(f"fixed gamma 0.9: mean weight error (target, obstacle, walkway) {np.round(bias, 3)}")
    print(
        f"LOO prefers free gamma in {sum(r['loo_best'] == 'free gamma' for r in rows)} of "
        f"{len(rows)}; elpd difference {np.mean([r['elpd_diff'] for r in rows]):.1f} nats (mean), "
        f"dse {np.mean([r['dse'] for r in rows]):.1f}"
    )


if __name__ == "__main__":
    main()
