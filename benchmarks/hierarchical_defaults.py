"""The hierarchical fit's default sampler, by measurement: one cohort of S subjects × 1,200
steps (simulated as :mod:`benchmarks.bench_hierarchical` does) fitted by
``bm.fit(steps, hierarchical=True)`` with the given warm-up and draws, or with the defaults;
prints one JSON line: wall time, the smallest bulk and tail ESS and the largest R-hat of the
population parameters, divergences, and the population weights against the truth in
posterior sd. Figures in docs/performance.md ("The hierarchical fit's default sampler").

    python -m benchmarks.hierarchical_defaults --subjects 50 [--warmup 500 --draws 500]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    import arviz_stats as azs

    import bayes_modirl as bm
    from benchmarks import data
    from benchmarks.bench_hierarchical import POPULATION_PARAMETERS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subjects", type=int, default=50)
    p.add_argument("--warmup", type=int, default=None, help="default: the fit's own")
    p.add_argument("--draws", type=int, default=None, help="default: the fit's own")
    args = p.parse_args()
    S = args.subjects
    weights = np.random.default_rng(S).dirichlet(20 * np.asarray(data.W_TRUE), size=S)
    steps = data.study_steps(S, 1200, seed=S, weights=weights)
    given = {k: v for k, v in (("warmup", args.warmup), ("draws", args.draws)) if v is not None}
    start = time.perf_counter()
    study = bm.fit(steps, hierarchical=True, qtables=data.qtables(), progress=False, **given)
    seconds = time.perf_counter() - start
    post = study.datatree["posterior"].dataset
    pop = [v for v in POPULATION_PARAMETERS if v in post]
    bulk = {v: float(np.min(azs.ess(post[v], method="bulk").values)) for v in pop}
    tail = {v: float(np.min(azs.ess(post[v], method="tail").values)) for v in pop}
    rhat = max(float(np.max(azs.rhat(post[v]).values)) for v in pop)
    w = post["pop_w"]
    mean, sd = w.mean(("chain", "draw")).values[0], w.std(("chain", "draw")).values[0]
    out = {
        "subjects": S,
        "chains": int(post.sizes["chain"]),
        "draws": int(post.sizes["draw"]),
        "seconds": round(seconds, 1),
        "ess_bulk_min": round(min(bulk.values())),
        "ess_tail_min": round(min(tail.values())),
        "r_hat_max": round(rhat, 4),
        "divergences": int(study.datatree["sample_stats"].dataset["diverging"].values.sum()),
        "pop_w": mean.round(3).tolist(),
        "pop_w_error_in_sd": ((mean - np.asarray(data.W_TRUE)) / sd).round(2).tolist(),
        "ess_bulk": {k: round(v) for k, v in bulk.items()},
        "ess_tail": {k: round(v) for k, v in tail.items()},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
