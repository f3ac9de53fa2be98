"""Long recordings: likelihood throughput from 10^2 to 10^7 steps, a 10^7-step fit, encoding.

Run from the repository root::

    .venv/bin/python benchmarks/scaling.py [--quick] [--max-steps 1e7] [--out FILE]
        [--fit-steps 1e7] [--encode-rows 1e7]

Sections (each printed as a table and stored in one JSON file, ``--out``):

- **bandwidth**: the machine's memory bandwidth, measured in the same run: a NumPy copy
  (``np.copyto``, 2 bytes moved per byte copied) and an XLA-compiled STREAM triad
  ``a = b + s * c`` (3 bytes per byte of ``a``), best of five, on arrays far larger than the
  caches.
- **throughput**: one evaluation of the log-likelihood and its gradient in (w, eta), jitted,
  at T = 10^2 ... ``--max-steps`` steps of walks simulated in the default world (w = 0.5,
  0.3, 0.2; eta = 30; trials of 300 steps), in float32 and float64, for three forms of the
  same data: ``(T,N,A)``, :func:`~bayes_modirl.inference.likelihood.log_likelihood` on the
  feature tensor; ``steps``, what NUTS evaluates on uncollapsed data (one row per step with
  a one-hot count, rows on the last axis); ``rows``, the data collapsed to distinct rows with
  action counts (:mod:`bayes_modirl.inference.sufficient`, padded to a shape bucket).
  Rows/s and GB/s (input bytes read per evaluation / seconds) are set against the bandwidth;
  ``speedup`` is steps over rows; ``collapse s`` is the one-off NumPy cost of collapsing;
  ``f32 err`` the relative difference of the float32 log-likelihood from float64's.
- **fit** (``--fit-steps``): a child process simulates that many steps, builds ``F`` and runs
  :func:`bayes_modirl.inference.fit_arrays` (NUTS, eta free, collapsed automatically); its
  wall time and peak resident memory (``wait4``) are reported with the time of each phase.
- **encode** (``--encode-rows``): a ``trajectories.csv`` of that many rows is made by tiling a
  simulated study (subjects relabelled), then ``bayes-modirl encode`` runs on it as a child
  process, chunked (the default for large files) and, with ``--encode-whole``, unchunked;
  wall time, peak memory and whether both wrote identical ``steps.csv`` files; with
  ``--encode-fit``, ``bayes-modirl fit`` then fits the encoded file (wall time, peak memory).

``--quick`` keeps to 10^5 steps and small bandwidth arrays (seconds).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import resource
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make ``benchmarks`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax
import jax.numpy as jnp
import numpy as np

from bayes_modirl.inference import collapse, counts_log_likelihood, log_likelihood
from bayes_modirl.inference.sufficient import (
    bucket_size,
    one_hot_counts,
    pad_rows,
    rows_last,
)

ROOT = Path(__file__).resolve().parent.parent
W_TRUE = np.array([0.5, 0.3, 0.2])
ETA = 30.0
TRIAL_STEPS = 300
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "scaling.json"


# ----------------------------------------------------------------------------------------
# data


def walk(n_steps: int, seed: int = 0, *, batch: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """Module states and actions of ``n_steps`` simulated steps (trials of 300 steps).

    Trials are simulated ``batch`` at a time, so memory stays at the size of the result.

    Returns
    -------
    states : numpy.ndarray of int16, shape (T, N)
    actions : numpy.ndarray of int8, shape (T,)
    """
    from tqdm.auto import tqdm

    from bayes_modirl.world.layout import sample_layout
    from bayes_modirl.world.qtables import load_qtables
    from bayes_modirl.world.walker import simulate

    qt = load_qtables()
    rng = np.random.default_rng(seed)
    states = np.empty((n_steps, qt.shape[0]), np.int16)
    actions = np.empty(n_steps, np.int8)
    done = 0
    with tqdm(total=n_steps, desc="simulating", unit="step", file=sys.stderr, disable=None) as bar:
        while done < n_steps:
            trials = min(batch, math.ceil((n_steps - done) / TRIAL_STEPS))
            layouts = [sample_layout(qt.config, rng) for _ in range(trials)]
            ep = simulate(layouts, W_TRUE, ETA, qt, TRIAL_STEPS, rng)
            k = min(n_steps - done, trials * TRIAL_STEPS)
            states[done : done + k] = ep.states.reshape(-1, qt.shape[0])[:k]
            actions[done : done + k] = ep.actions.reshape(-1)[:k]
            done += k
            bar.update(k)
    return states, actions


def features(states: np.ndarray, dtype: Any = np.float64) -> np.ndarray:
    """``F[t, n, a] = Q1^(n)(s_t^(n), a)`` of the default world, shape (T, N, A)."""
    from bayes_modirl.world.qtables import load_qtables

    return load_qtables().features(states).astype(dtype, copy=False)


# ----------------------------------------------------------------------------------------
# measuring


def best_seconds(fn: Callable[[], Any], *, min_time: float, min_repeats: int = 3) -> float:
    """Fastest of repeated ``fn()`` calls lasting at least ``min_time`` in total.

    The fastest call is the one least disturbed by other work on a shared machine.
    """
    times: list[float] = []
    while len(times) < min_repeats or sum(times) < min_time:
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
        if len(times) >= 200:
            break
    return float(np.min(times))


def bandwidth(n_bytes: int) -> dict[str, float]:
    """Memory bandwidth in GB/s: NumPy copy and an XLA STREAM triad, best of five."""
    src, dst = np.ones(n_bytes // 8), np.empty(n_bytes // 8)
    copy = min(_seconds(partial(np.copyto, dst, src)) for _ in range(5))
    src = dst = None
    triad = jax.jit(lambda a, b, c: b + 3.0 * c, donate_argnums=0)  # writes into a's buffer
    a, b, c = (jnp.full(n_bytes // 4, v, jnp.float32) for v in (0.0, 1.0, 2.0))
    a = jax.block_until_ready(triad(a, b, c))
    t_triad = np.inf
    for _ in range(5):
        start = time.perf_counter()
        a = jax.block_until_ready(triad(a, b, c))
        t_triad = min(t_triad, time.perf_counter() - start)
    return {
        "array_mib": n_bytes / 2**20,
        "copy_gb_s": 2 * n_bytes / copy / 1e9,
        "triad_gb_s": 3 * n_bytes / t_triad / 1e9,
    }


def _seconds(fn: Callable[[], Any]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _params(dtype: Any) -> tuple[jax.Array, jax.Array]:
    return jnp.asarray(W_TRUE, dtype), jnp.asarray(ETA, dtype)


@jax.jit
def _layout_value_and_grad(params, F, actions):
    return jax.value_and_grad(lambda p: log_likelihood(F, actions, p[0], p[1]))(params)


@jax.jit
def _rows_value_and_grad(params, F, counts):
    return jax.value_and_grad(lambda p: counts_log_likelihood(F, counts, p[0], p[1]))(params)


def throughput(
    states: np.ndarray, actions: np.ndarray, sizes: Sequence[int], *, min_time: float
) -> list[dict[str, Any]]:
    """Value-and-gradient timings for every T and dtype.

    Three forms of the same data: ``layout`` is :func:`log_likelihood` on ``F`` (T, N, A);
    ``steps`` is what NUTS evaluates for uncollapsed data, one row per step with a one-hot
    count, rows last; ``rows`` the data collapsed to distinct rows (padded to a bucket).
    """
    out: list[dict[str, Any]] = []
    for T in sizes:
        F64 = features(states[:T])
        a = actions[:T].astype(np.int32)
        start = time.perf_counter()
        c = collapse(F64, a)
        collapse_s = time.perf_counter() - start
        size = bucket_size(c.n_rows)
        values = {}
        for name, dtype in (("float32", np.float32), ("float64", np.float64)):
            item = np.dtype(dtype).itemsize
            with jax.enable_x64(dtype == np.float64):
                p = _params(dtype)
                forms = {
                    "layout": (_layout_value_and_grad, F64.astype(dtype), a),
                    "steps": (
                        _rows_value_and_grad,
                        *rows_last(F64, one_hot_counts(a, np.ones(T, bool), 5), dtype),
                    ),
                    "rows": (
                        _rows_value_and_grad,
                        *rows_last(*pad_rows(size, c.F, c.counts), dtype),
                    ),
                }
                row: dict[str, Any] = {
                    "T": T,
                    "dtype": name,
                    "distinct_rows": c.n_rows,
                    "bucket": size,
                    "collapse_s": collapse_s,
                }
                for form, (fn, x, y) in forms.items():
                    x, y = jnp.asarray(x), jnp.asarray(y)
                    value = float(fn(p, x, y)[0])  # compiles
                    seconds = best_seconds(partial(fn, p, x, y), min_time=min_time)
                    n_rows = x.shape[0] if form == "layout" else x.shape[-1]
                    row[f"{form}_s"] = seconds
                    row[f"{form}_rows_per_s"] = n_rows / seconds
                    row[f"{form}_steps_per_s"] = T / seconds
                    row[f"{form}_gb_s"] = (
                        (x.size * item + y.size * y.dtype.itemsize) / seconds / 1e9
                    )
                    values[(name, form)] = value
                    del x, y
                del forms
            row["speedup"] = row["steps_s"] / row["rows_s"]
            out.append(row)
        ref = values[("float64", "layout")]
        for row in out[-2:]:
            row["float32_error"] = abs(values[("float32", "steps")] - ref) / abs(ref)
            row["rows_minus_layout_rel"] = max(
                abs(values[(row["dtype"], f)] - values[(row["dtype"], "layout")])
                / abs(values[(row["dtype"], "layout")])
                for f in ("steps", "rows")
            )
    return out


# ----------------------------------------------------------------------------------------
# the long fit and the long encoding, in child processes


def fit_worker(
    n_steps: int, draws: int, warmup: int, chains: int, dense_mass: bool = True
) -> dict[str, Any]:
    """Simulate, build ``F`` and fit with NUTS (eta free); timings and peak memory per phase."""
    from bayes_modirl.inference import fit_arrays

    phases: dict[str, Any] = {}

    def mark(name: str, start: float) -> None:
        phases[name] = {
            "s": time.perf_counter() - start,
            "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        }

    start = time.perf_counter()
    states, actions = walk(n_steps, seed=1)
    mark("simulate", start)
    start = time.perf_counter()
    F = features(states)
    mark("features", start)
    start = time.perf_counter()
    res = fit_arrays(
        F,
        actions.astype(np.int64),
        method="nuts",
        draws=draws,
        warmup=warmup,
        chains=chains,
        dense_mass=dense_mass,
    )
    mark("fit_arrays", start)
    dt = res.datatree
    return {
        "n_steps": n_steps,
        "draws": draws,
        "warmup": warmup,
        "chains": chains,
        "dense_mass": dense_mass,
        "leapfrog_steps_mean": float(dt["sample_stats"]["n_steps"].mean()),
        "collapsed": int(dt.attrs["collapsed"]),
        "n_rows": int(dt.attrs["n_rows"]),
        "phases": phases,
        "weights_mean": res.summary["weights"]["mean"],
        "weights_sd": res.summary["weights"]["sd"],
        "eta": res.summary["eta"],
        "diagnostics": {
            k: res.summary["diagnostics"].get(k)
            for k in ("r_hat_max", "ess_bulk_min", "divergences")
        },
        "groups": sorted(dt.children),
    }


def long_fit(
    n_steps: int, draws: int, warmup: int, chains: int, dense_mass: bool = True
) -> dict[str, Any]:
    """:func:`fit_worker` in a child process, with its wall time and peak memory."""
    from benchmarks.measure import run_process

    cmd = [sys.executable, str(Path(__file__).resolve()), "--fit-worker", str(n_steps)]
    cmd += ["--draws", str(draws), "--warmup", str(warmup), "--chains", str(chains)]
    cmd += [] if dense_mass else ["--diagonal-mass"]
    proc = run_process(cmd, cwd=ROOT, timeout=7200)
    out = json.loads(proc.output.strip().splitlines()[-1])
    return {**out, "wall_s": proc.wall, "cpu_s": proc.cpu, "max_rss_mib": proc.max_rss_mib}


def write_long_trajectories(
    n_rows: int, folder: Path, *, n_trials: int = 100, seed: int = 0
) -> tuple[Path, Path]:
    """A ``trajectories.csv`` of ``n_rows`` rows and its ``layout.csv``, by tiling a study.

    One simulated subject's ``n_trials`` trials (300 steps, per-trial layouts without a
    subject column) are written again under new subject labels until the file has
    ``n_rows`` rows (the last subject may be cut short, though never to a trial of fewer than
    ten samples, which are left out).
    """
    from bayes_modirl.workflow.simulate import simulate_study

    study = simulate_study(W_TRUE, ETA, n_trials=n_trials, n_steps=TRIAL_STEPS, seed=seed)
    traj = study.trajectories
    layout = study.layout.drop(columns="subject")
    layout.to_csv(folder / "layout.csv", index=False, float_format="%.6f")
    path = folder / "trajectories.csv"
    reps = math.ceil(n_rows / len(traj))
    with open(path, "w") as f:
        for k in range(reps):
            part = traj.assign(subject=f"S{k + 1:04d}")
            if (k + 1) * len(traj) > n_rows:
                part = part.iloc[: n_rows - k * len(traj)]
                if part.groupby("trial", sort=False).size().iloc[-1] < 10:
                    part = part[part["trial"] != part["trial"].iloc[-1]]
            part.to_csv(f, index=False, header=k == 0, float_format="%.6f")
    return path, folder / "layout.csv"


def long_encode(
    n_rows: int, whole: bool, fit: tuple[int, int, int] | None = None
) -> dict[str, Any]:
    """``bayes-modirl encode`` on an ``n_rows``-row file: chunked and (optionally) whole.

    With ``fit = (draws, warmup, chains)``, ``bayes-modirl fit`` then runs on the encoded
    ``steps.csv`` (its steps repeat the tiled study's, so they have few distinct rows).
    """
    from benchmarks.measure import run_process

    cli = str(Path(sys.executable).with_name("bayes-modirl"))
    with tempfile.TemporaryDirectory(prefix="scaling-encode-") as tmp:
        folder = Path(tmp)
        start = time.perf_counter()
        traj, layout = write_long_trajectories(n_rows, folder)
        out: dict[str, Any] = {
            "rows": n_rows,
            "file_mib": traj.stat().st_size / 2**20,
            "write_s": time.perf_counter() - start,
        }
        digests = {}
        for mode in ("chunked", "whole") if whole else ("chunked",):
            target = folder / f"steps_{mode}.csv"
            cmd = [cli, "encode", str(traj), str(layout), "--out", str(target)]
            cmd += ["--chunk-rows", "0"] if mode == "whole" else []
            proc = run_process(cmd, cwd=ROOT, timeout=7200)
            digests[mode] = hashlib.sha256(target.read_bytes()).hexdigest()
            out[mode] = {
                "wall_s": proc.wall,
                "cpu_s": proc.cpu,
                "max_rss_mib": proc.max_rss_mib,
                "steps": sum(1 for _ in open(target)) - 1,
                "report": proc.output.strip().splitlines()[-2],
            }
        if whole:
            out["identical"] = digests["chunked"] == digests["whole"]
        if fit is not None:  # the encoded file, fitted from the command line
            cmd = [cli, "fit", str(folder / "steps_chunked.csv"), "--json"]
            cmd += ["--draws", str(fit[0]), "--warmup", str(fit[1]), "--chains", str(fit[2])]
            proc = run_process(cmd, cwd=ROOT, timeout=7200)
            fitted = json.loads(proc.output.strip().splitlines()[-1])["fits"][0]
            out["fit_cli"] = {
                "wall_s": proc.wall,
                "cpu_s": proc.cpu,
                "max_rss_mib": proc.max_rss_mib,
                "n_steps": fitted["n_steps"],
                "weights_mean": fitted["weights"]["mean"],
                "seconds_in_fit": fitted["seconds"],
            }
        return out


# ----------------------------------------------------------------------------------------
# report


def _table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'T':>9} {'dtype':>7} {'rows U':>8} {'(T,N,A) ms':>10} {'steps ms':>9} "
        f"{'Mrow/s':>7} {'GB/s':>6} {'rows ms':>8} {'Mstep/s':>8} {'GB/s':>6} "
        f"{'speedup':>7} {'collapse s':>10} {'f32 err':>8}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['T']:>9} {r['dtype']:>7} {r['distinct_rows']:>8} {1e3 * r['layout_s']:>10.3f} "
            f"{1e3 * r['steps_s']:>9.3f} {r['steps_rows_per_s'] / 1e6:>7.1f} "
            f"{r['steps_gb_s']:>6.2f} {1e3 * r['rows_s']:>8.3f} "
            f"{r['rows_steps_per_s'] / 1e6:>8.1f} {r['rows_gb_s']:>6.2f} {r['speedup']:>7.1f} "
            f"{r['collapse_s']:>10.3f} {r['float32_error']:>8.1e}"
        )
    return "\n".join(lines)


def _machine() -> dict[str, Any]:
    try:
        from benchmarks.machine import describe_machine

        return describe_machine()
    except ImportError:
        return {"jax_devices": [str(d) for d in jax.devices()], "cores": os.cpu_count()}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the benchmark; returns what it writes to ``--out``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="up to 1e5 steps, small arrays")
    p.add_argument("--max-steps", type=float, default=None, help="largest T (1e7; quick 1e5)")
    p.add_argument("--bandwidth-mib", type=int, default=None, help="array size (512; quick 64)")
    p.add_argument("--fit-steps", type=float, default=None, help="also fit this many steps")
    p.add_argument("--draws", type=int, default=500, help="NUTS draws per chain of --fit-steps")
    p.add_argument("--warmup", type=int, default=500, help="NUTS warm-up of --fit-steps")
    p.add_argument("--chains", type=int, default=2, help="NUTS chains of --fit-steps")
    p.add_argument(
        "--diagonal-mass", action="store_true", help="diagonal NUTS metric for --fit-steps"
    )
    p.add_argument("--encode-rows", type=float, default=None, help="also encode this many rows")
    p.add_argument("--encode-whole", action="store_true", help="also encode it unchunked")
    p.add_argument("--encode-fit", action="store_true", help="then fit the encoded steps.csv")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file to write")
    p.add_argument("--fit-worker", type=float, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    if args.fit_worker is not None:
        result = fit_worker(
            int(args.fit_worker), args.draws, args.warmup, args.chains, not args.diagonal_mass
        )
        print(json.dumps(result))
        return result

    max_steps = int(args.max_steps or (1e5 if args.quick else 1e7))
    sizes = [10**k for k in range(2, 8) if 10**k <= max_steps] or [max_steps]
    mib = args.bandwidth_mib or (64 if args.quick else 512)
    result: dict[str, Any] = {"machine": _machine(), "quick": bool(args.quick)}

    result["bandwidth"] = bw = bandwidth(mib * 2**20)
    print(
        f"memory bandwidth ({mib} MiB arrays): copy {bw['copy_gb_s']:.2f} GB/s, "
        f"XLA triad {bw['triad_gb_s']:.2f} GB/s"
    )
    states, actions = walk(max(sizes), seed=0)
    rows = throughput(states, actions, sizes, min_time=0.2 if args.quick else 1.0)
    del states, actions
    result["throughput"] = rows
    print("log-likelihood + gradient, one evaluation (steps: T rows; rows: distinct rows)")
    print(_table(rows))

    if args.fit_steps:
        result["fit"] = fit = long_fit(
            int(args.fit_steps), args.draws, args.warmup, args.chains, not args.diagonal_mass
        )
        print(
            f"fit of {fit['n_steps']} steps ({fit['chains']} x ({fit['warmup']} + "
            f"{fit['draws']}) NUTS, eta free, {'dense' if fit['dense_mass'] else 'diagonal'} "
            f"mass): {fit['n_rows']} distinct rows, {fit['leapfrog_steps_mean']:.1f} leapfrog "
            "steps per draw, "
            f"wall {fit['wall_s']:.1f} s, peak memory {fit['max_rss_mib']:.0f} MiB; phases "
            + ", ".join(f"{k} {v['s']:.1f} s" for k, v in fit["phases"].items())
        )
    if args.encode_rows:
        fit_args = (args.draws, args.warmup, args.chains) if args.encode_fit else None
        result["encode"] = enc = long_encode(int(args.encode_rows), args.encode_whole, fit_args)
        for mode in ("chunked", "whole"):
            if mode in enc:
                e = enc[mode]
                print(
                    f"encode {enc['rows']} rows ({enc['file_mib']:.0f} MiB), {mode}: "
                    f"wall {e['wall_s']:.1f} s, peak memory {e['max_rss_mib']:.0f} MiB, "
                    f"{e['steps']} steps"
                )
        if "identical" in enc:
            print(f"chunked and whole steps.csv identical: {enc['identical']}")
        if "fit_cli" in enc:
            f = enc["fit_cli"]
            print(
                f"bayes-modirl fit of the encoded {f['n_steps']} steps: wall {f['wall_s']:.1f} s, "
                f"peak memory {f['max_rss_mib']:.0f} MiB"
            )

    from bayes_modirl.workflow.files import write_json

    write_json(args.out, result)
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
