"""Whole-process timings of NUTS fits through the public API, for before/after comparisons.

Run it once per checkout, each in a fresh process, alternating (docs/performance.md, "One
NUTS core: before and after")::

    PYTHONPATH=CHECKOUT .venv/bin/python benchmarks/bench_nuts_core.py single
    PYTHONPATH=CHECKOUT .venv/bin/python benchmarks/bench_nuts_core.py cohort
    PYTHONPATH=CHECKOUT .venv/bin/python benchmarks/bench_nuts_core.py cohort20

``single``: one walker, 4 trials × 300 steps, η free, the defaults, fitted twice (cold, then
warm); ``cohort``: 8 subjects × 300 steps in two populations, 4 chains × (300 + 300), the
chains in this process; ``cohort20``: 20 subjects × 300 steps, two groups, the defaults
(chains in worker processes). Prints one JSON line: seconds, posterior means, diagnostics.
"""

from __future__ import annotations

import json
import sys
import time
import warnings

T0 = time.perf_counter()


def main(kind: str) -> dict:
    import numpy as np

    import bayes_modirl as bm
    from bayes_modirl.workflow.simulate import simulate_study
    from bayes_modirl.world.qtables import load_qtables

    warnings.simplefilter("ignore")
    q = load_qtables()
    out: dict = {"kind": kind}
    if kind == "single":
        study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=4, n_steps=300, seed=1, qtables=q)
        for label, seed in (("first_s", 0), ("second_s", 1)):
            start = time.perf_counter()
            fit = bm.fit(study.steps, qtables=q, seed=seed)
            out[label] = time.perf_counter() - start
            if seed == 0:
                summary = fit.fits[0].summary
                out["w"] = summary["weights"]["mean"]
                out["ess_bulk_min"] = summary["diagnostics"]["ess_bulk_min"]
    else:
        n = 8 if kind == "cohort" else 20
        w = np.array([[0.5, 0.3, 0.2]] * (n // 2) + [[0.3, 0.3, 0.4]] * (n // 2))
        study = simulate_study(w, 30.0, n_subjects=n, n_trials=2, n_steps=150, seed=2, qtables=q)
        groups = {f"S{i + 1:02d}": "A" if i < n // 2 else "B" for i in range(n)}
        sizes = {"draws": 300, "warmup": 300} if kind == "cohort" else {}
        start = time.perf_counter()
        fit = bm.fit(study.steps, qtables=q, hierarchical=True, groups=groups, seed=0, **sizes)
        out["fit_s"] = time.perf_counter() - start
        pops = [f for f in fit.fits if f.subject.startswith("population")]
        out["pop_w"] = {f.subject: f.summary["weights"]["mean"] for f in pops}
        out["r_hat_max"] = pops[0].summary["diagnostics"]["r_hat_max"]
    out["process_s"] = time.perf_counter() - T0
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1] if len(sys.argv) > 1 else "single")))
