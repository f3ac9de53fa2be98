"""One process that fits the single-subject NUTS model with one engine, for cold/warm timing.

Run as its own process, so that its wall time from the shell is the whole cost a user pays
(interpreter start, imports, model building, compilation, sampling, summary)::

    python benchmarks/fit_worker.py --engine {package,pymc} --data data.npz --out result \
        [--fits 2] [--draws 1000] [--warmup 500] [--chains 4] [--seed 0] [--cache-dir DIR]

``data.npz`` holds ``F`` (K, T, N, A) and ``actions`` (K, T); fit ``i`` uses data set
``i % K`` and seed ``seed + i``. The first fit of the process is *cold* (compilation
included), later ones are *warm* (same shapes, compiled code reused where the engine can).

Both engines sample the same posterior: ``w ~ Dirichlet(1)``, ``eta ~ LogNormal(log 10,
1.5)`` (the package's :data:`~bayes_modirl.inference.model.ETA_PRIOR`), and one softmax
action per step with logits ``eta * sum_n w_n F[t, n, :]``; both return a posterior with
sample statistics and run their convergence checks (the package's summary, PyMC's default
``compute_convergence_checks``). Neither computes pointwise log-likelihoods or posterior
predictive draws (unless ``--groups``).

- ``package``: :func:`bayes_modirl.inference.fit_arrays` with ``method="nuts"``;
  ``--cache-dir`` turns on JAX's persistent compilation cache there; ``--groups`` adds the
  pointwise log-likelihood and posterior-predictive groups (the default of ``fit_arrays``).
- ``pymc``: ``pymc.sample`` with its defaults (PyTensor C backend; chains in
  ``min(4, cores)`` processes). The data enter through ``pm.Data`` and the second fit swaps
  them with ``pm.set_data``, as a user refitting new data would. This engine needs only
  numpy and pymc (the benchmark environment ``.venv-bench``), not this package.

Outputs ``<out>.json`` (per-fit seconds, the time to import the engine, the time from
interpreter start to the end of the first fit, versions) and ``<out>.npz`` (draws ``w``
(fits, C, D, N) and ``eta`` (fits, C, D)).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

ETA_PRIOR_LOC = float(np.log(10.0))
ETA_PRIOR_SCALE = 1.5
"""The package's LogNormal prior of a free eta, restated so that the PyMC engine does not
import the package (checked against ``ETA_PRIOR`` by the tests)."""

Fit = Callable[[np.ndarray, np.ndarray, int], tuple[np.ndarray, np.ndarray]]


def _versions(packages: tuple[str, ...]) -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for p in packages:
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            out[p] = "not installed"
    return out


def package_engine(args: argparse.Namespace) -> tuple[Fit, dict[str, str]]:
    """The package's NUTS: ``fit_arrays(F, actions, method="nuts")``."""
    import bayes_modirl.inference as bi

    if args.cache_dir:
        bi.enable_compilation_cache(args.cache_dir)

    def fit(F: np.ndarray, actions: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
        res = bi.fit_arrays(
            F,
            actions,
            method="nuts",
            seed=seed,
            draws=args.draws,
            warmup=args.warmup,
            chains=args.chains,
            log_likelihood=args.groups,
            posterior_predictive=args.groups,
        )
        post = res.datatree["posterior"].dataset
        return post["w"].values, post["eta"].values

    import jax

    info = _versions(("bayes_modirl", "jax", "jaxlib", "numpyro", "numpy"))
    info["device"] = str(jax.devices()[0])
    return fit, info


def pymc_engine(args: argparse.Namespace) -> tuple[Fit, dict[str, str]]:
    """PyMC's NUTS on the same model, data swapped with ``pm.set_data`` between fits."""
    import pymc as pm

    state: dict[str, object] = {}

    def fit(F: np.ndarray, actions: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
        if "model" not in state:
            with pm.Model() as model:
                F_data = pm.Data("F", F)
                a_data = pm.Data("actions", actions)
                w = pm.Dirichlet("w", a=np.ones(F.shape[1]))
                eta = pm.LogNormal("eta", mu=ETA_PRIOR_LOC, sigma=ETA_PRIOR_SCALE)
                logits = eta * (F_data * w[None, :, None]).sum(axis=1)
                pm.Categorical("action", logit_p=logits, observed=a_data)
            state["model"] = model
        model = state["model"]
        with model:
            pm.set_data({"F": F, "actions": actions})
            dt = pm.sample(
                draws=args.draws,
                tune=args.warmup,
                chains=args.chains,
                random_seed=seed,
                progressbar=False,
            )
        post = dt["posterior"].dataset
        return post["w"].values, post["eta"].values

    return fit, _versions(("pymc", "pytensor", "numpy", "scipy"))


ENGINES = {"package": package_engine, "pymc": pymc_engine}


def main(argv: list[str] | None = None) -> None:
    """Fit ``--fits`` times, then write ``<out>.json`` and ``<out>.npz``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", choices=sorted(ENGINES), required=True)
    parser.add_argument("--data", required=True, help=".npz with F (K, T, N, A), actions (K, T)")
    parser.add_argument("--out", required=True, help="output path without extension")
    parser.add_argument("--fits", type=int, default=2)
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache-dir", help="JAX persistent compilation cache (package engine)")
    parser.add_argument(
        "--groups",
        action="store_true",
        help="package engine: also the log-likelihood and posterior-predictive groups",
    )
    parser.add_argument(
        "--started",
        type=float,
        help="time.time() when the parent launched this process (to count interpreter start)",
    )
    args = parser.parse_args(argv)
    data = np.load(args.data)
    F_all, actions_all = data["F"], data["actions"]
    if F_all.ndim != 4 or actions_all.shape != F_all.shape[:2]:
        parser.error(f"{args.data}: need F (K, T, N, A) and actions (K, T)")

    start = time.perf_counter()
    fit, info = ENGINES[args.engine](args)
    import_seconds = time.perf_counter() - start
    seconds, w, eta = [], [], []
    for i in range(args.fits):
        k = i % len(F_all)
        start = time.perf_counter()
        w_i, eta_i = fit(F_all[k], actions_all[k], args.seed + i)
        seconds.append(time.perf_counter() - start)
        if i == 0:
            first_done = time.time()
        w.append(w_i)
        eta.append(eta_i)
    out = Path(args.out)
    np.savez(out.with_suffix(".npz"), w=np.stack(w), eta=np.stack(eta))
    report = {
        "engine": args.engine,
        "seconds": seconds,
        "start_to_first_fit": None if args.started is None else first_done - args.started,
        "import_seconds": import_seconds,
        "versions": info,
        "pid": os.getpid(),
    }
    out.with_suffix(".json").write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
