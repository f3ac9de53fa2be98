"""Single-subject NUTS fits: warm and cold times, a timing breakdown, and many subjects.

- *warm*: :func:`bayes_modirl.inference.fit_arrays` (``method="nuts"``, eta free, all its
  default groups: posterior, sample stats, pointwise log-likelihood, posterior predictive,
  summary) on new data of a shape already compiled in this process;
- *cold*: the same fit as the only work of a fresh process (:mod:`benchmarks.fit_worker`
  with ``--groups``), without and with JAX's persistent compilation cache;
- breakdown of the warm fit: the sampler alone (no extra groups), and the cost of one
  log-likelihood gradient times the number of leapfrog steps NUTS took;
- many subjects: :func:`bayes_modirl.fit` with ``by_subject=True`` on subjects of different
  lengths (padded and masked by the package), counting XLA compilations by function.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import bayes_modirl as bm
import bayes_modirl.inference as bi
from benchmarks import data
from benchmarks.bench_nuts import run_worker
from benchmarks.config import Context
from benchmarks.measure import CompileCounter, repeat
from benchmarks.report import Result

__all__ = ["GROUP", "gradient_seconds", "run"]

GROUP = "single-fit"


def gradient_seconds(
    F: np.ndarray,
    actions: np.ndarray,
    n: int = 2000,
    loglik: Callable[..., jax.Array] = bi.log_likelihood,
) -> float:
    """Seconds per value-and-gradient of the log-likelihood in (w, eta), inside a compiled loop.

    The loop is what NUTS runs between draws; its cost per iteration is the arithmetic of
    one leapfrog step's gradient without Python dispatch. ``loglik(F, actions, w, eta)``
    defaults to the package's :func:`~bayes_modirl.inference.log_likelihood`.
    """
    Fj, aj = jnp.asarray(F), jnp.asarray(actions)
    grad = jax.value_and_grad(loglik, argnums=(2, 3))

    def loop(F, actions, w, eta):
        def body(_, carry):
            w, eta = carry
            _, (gw, geta) = grad(F, actions, w, eta)
            return w + 1e-12 * gw, eta + 1e-12 * geta

        return jax.lax.fori_loop(0, n, body, (w, eta))

    loop = jax.jit(loop)
    start = (Fj, aj, jnp.asarray(data.W_TRUE, Fj.dtype), jnp.asarray(data.ETA, Fj.dtype))
    jax.block_until_ready(loop(*start))
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(loop(*start))
        best = min(best, (time.perf_counter() - t) / n)
    return best


def _warm(ctx: Context, T: int) -> tuple[list[Result], dict]:
    s = ctx.sizes
    sets = [data.world_data(T, seed) for seed in range(s.warm_repeats + 1)]
    opts = {"method": "nuts", "draws": s.draws, "warmup": s.warmup, "chains": s.chains}

    def full(i: int) -> bi.FitResult:
        return bi.fit_arrays(*sets[i], seed=i, **opts)

    def bare(i: int) -> bi.FitResult:
        return bi.fit_arrays(
            *sets[i], seed=i, log_likelihood=False, posterior_predictive=False, **opts
        )

    first = repeat(full, 1)[0][0]
    timings, fits = repeat(lambda i: full(i + 1), s.warm_repeats)
    bare(0)
    bare_timings, _ = repeat(lambda i: bare(i + 1), s.warm_repeats)
    warm = statistics.median(t.wall for t in timings)
    sampler = statistics.median(t.wall for t in bare_timings)
    leapfrogs = [
        int(f.datatree["sample_stats"].dataset["n_steps"].values.sum())
        * (s.warmup + s.draws)
        / s.draws
        for f in fits
    ]
    grad = gradient_seconds(*sets[0])
    arithmetic = statistics.median(leapfrogs) * grad
    case = f"T={T}, {s.chains} x ({s.warmup} + {s.draws})"
    results = [
        Result(GROUP, f"{case}: warm fit", warm, "s", "<= 1", "fit_arrays, all groups"),
        Result(GROUP, f"{case}: warm sampler only", sampler, "s", note="no log-lik / predictive"),
        Result(GROUP, f"{case}: gradient", grad * 1e6, "us", note="log-lik + grad, compiled loop"),
        Result(
            GROUP,
            f"{case}: leapfrog steps",
            statistics.median(leapfrogs),
            "",
            note="est. incl. warm-up",
        ),
        Result(GROUP, f"{case}: gradients x leapfrogs", arithmetic, "s", note="arithmetic share"),
        Result(GROUP, f"{case}: first fit in process", first.wall, "s", note="compiles"),
    ]
    detail = {
        "warm_seconds": [t.wall for t in timings],
        "warm_cpu_seconds": [t.cpu for t in timings],
        "sampler_seconds": [t.wall for t in bare_timings],
        "first_fit_seconds": first.wall,
        "gradient_seconds": grad,
        "leapfrogs_estimated": leapfrogs,
        "ess_bulk_min": [f.summary["diagnostics"]["ess_bulk_min"] for f in fits],
    }
    return results, detail


def _cold(ctx: Context, T: int) -> tuple[list[Result], dict]:
    F, actions = data.world_data(T, seed=0)
    path = ctx.workdir / f"single_{T}.npz"
    np.savez(path, F=F[None], actions=actions[None])
    cache = ctx.workdir / f"jax-cache-{T}"
    kw = {"fits": 1, "extra": ("--groups",)}
    plain = run_worker(ctx, sys.executable, "package", path, f"single {T}", **kw)
    run_worker(ctx, sys.executable, "package", path, f"single {T} fill", cache_dir=cache, **kw)
    cached = run_worker(
        ctx, sys.executable, "package", path, f"single {T} cache", cache_dir=cache, **kw
    )
    s = ctx.sizes
    case = f"T={T}, {s.chains} x ({s.warmup} + {s.draws})"
    results = [
        Result(GROUP, f"{case}: cold process, no cache", plain["process_wall"], "s", "<= 10"),
        Result(GROUP, f"{case}: cold process, JAX cache", cached["process_wall"], "s", "<= 10"),
        Result(GROUP, f"{case}: cold, of which imports", plain["import_seconds"], "s"),
        Result(GROUP, f"{case}: cold, of which the fit (compiles)", plain["fit_seconds"][0], "s"),
        Result(GROUP, f"{case}: cold, of which the fit, JAX cache", cached["fit_seconds"][0], "s"),
    ]
    detail = {"no_cache": plain, "cache": cached}
    for r in (plain, cached):
        r.pop("posterior")
    return results, detail


def _many(ctx: Context) -> tuple[list[Result], dict]:
    s = ctx.sizes
    rng = np.random.default_rng(7)
    lengths = rng.integers(s.many_steps[0], s.many_steps[1] + 1, size=s.many_subjects)
    steps = data.study_steps(s.many_subjects, lengths, seed=11)
    with CompileCounter() as compiles:
        t = time.perf_counter()
        study = bm.fit(
            steps,
            method="nuts",
            by_subject=True,
            draws=s.many_draws,
            warmup=s.many_draws,
            chains=s.chains,
            qtables=data.qtables(),
            progress=True,
        )
        seconds = time.perf_counter() - t
    if len(study.fits) != s.many_subjects:
        raise RuntimeError(f"{len(study.fits)} fits for {s.many_subjects} subjects")
    program, program_count = compiles.heaviest()
    again = {k: n - 1 for k, n in compiles.by_function.items() if n > 1}
    again_seconds = sum(compiles.seconds_by_function[k] for k in again)
    case = f"{s.many_subjects} subjects of {s.many_steps[0]}-{s.many_steps[1]} steps"
    results = [
        Result(GROUP, f"{case}: XLA compilations, total", compiles.total, ""),
        Result(
            GROUP,
            f"{case}: compilations of the sampler program",
            program_count,
            "",
            "<= 1",
            f"{program}, {compiles.seconds_by_function[program]:.1f} s",
        ),
        Result(
            GROUP,
            f"{case}: recompilations of any function",
            sum(again.values()),
            "",
            note=f"{again_seconds:.2f} s: " + ", ".join(f"{k} x{n}" for k, n in again.items()),
        ),
        Result(
            GROUP,
            f"{case}: seconds per subject",
            seconds / s.many_subjects,
            "s",
            note=f"{s.chains} x ({s.many_draws} + {s.many_draws}), all groups",
        ),
    ]
    detail = {
        "lengths": lengths.tolist(),
        "compilations_by_function": dict(compiles.by_function),
        "compile_seconds_by_function": dict(compiles.seconds_by_function),
        "seconds": seconds,
    }
    return results, detail


def run(ctx: Context) -> list[Result]:
    """Warm, cold and many-subject fits."""
    results, details = [], {}
    for T in ctx.sizes.single_steps:
        r, d = _warm(ctx, T)
        results += r
        details[f"warm T={T}"] = d
    for T in ctx.sizes.single_steps:
        r, d = _cold(ctx, T)
        results += r
        details[f"cold T={T}"] = d
    r, d = _many(ctx)
    results += r
    details["many subjects"] = d
    ctx.details[GROUP] = details
    return results
