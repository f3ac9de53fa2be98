"""NUTS chains of a NumPyro model, run in parallel worker processes on a multi-core CPU.

On CPU, XLA runs one NUTS chain on one core, so a 4-chain fit on 2 cores takes twice as long
sequentially as it has to. NumPyro's own parallel chains need several host "devices", set
before JAX starts, and after them later compilations in the same process can take gigabytes
of memory. Here each worker is a fresh process (``spawn``) that runs whole chains and sends
back the draws, so the calling process is left as it was. The chains are the program of
:func:`~bayes_modirl.inference.nuts_core.chains_program`, each worker's progress sent back
through its progress calls.

Chain ``c`` always starts from the key ``fold_in(key(seed), c)`` and is run by the same
compiled code, so the draws do not depend on how many workers there are (or whether there
are any): a fit is reproduced exactly from its seed on any machine.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue as queue_mod
import sys
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from bayes_modirl.inference.nuts_core import NutsSettings, chain_keys, chains_program, reporting

__all__ = ["available_cores", "sample_chains"]


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


def _run_chains(
    model: Callable[..., None],
    model_args: tuple,
    model_kwargs: dict[str, Any],
    chain_ids: Sequence[int],
    seed: int,
    settings: NutsSettings,
    inverse_mass_matrix: dict[tuple[str, ...], np.ndarray] | None = None,
    init_values: dict[str, np.ndarray] | None = None,
    report: Callable[[int, int], None] | None = None,
) -> dict[int, tuple[dict[str, np.ndarray], dict[str, np.ndarray]]]:
    """Run the chains ``chain_ids`` one after another in the core's compiled program.

    Returns, per chain, the draws of every site (``draws``, ...) — sampled and deterministic,
    on the constrained scale — and the sampler statistics (``draws``,).
    """
    program = jax.jit(chains_program(model, settings, model_kwargs=model_kwargs, report=True))
    args = tuple(jnp.asarray(a) if isinstance(a, np.ndarray) else a for a in model_args)
    start = None if init_values is None else {k: jnp.asarray(v) for k, v in init_values.items()}
    metric = (
        None
        if inverse_mass_matrix is None
        else {k: jnp.asarray(v) for k, v in inverse_mass_matrix.items()}
    )
    key = jax.random.key(seed)
    out = {}
    with reporting(report or (lambda c, i: None)) as token:
        for c in chain_ids:
            values, stats = program(
                chain_keys(key, 1, first=c), token, start, metric, jnp.array([c]), *args
            )
            out[c] = jax.tree.map(lambda x: np.asarray(x)[0], (values, stats))
        jax.effects_barrier()
    return out


def _worker(wid, model, model_args, model_kwargs, chain_ids, job, q, cache):
    """Entry point of a worker process: runs its chains, sends progress and results to ``q``."""
    try:
        if cache:
            from bayes_modirl.inference.compilation import enable_compilation_cache

            enable_compilation_cache(cache)
        report = lambda c, i: q.put(("progress", c, i))  # noqa: E731
        out = _run_chains(model, model_args, model_kwargs, chain_ids, *job, report=report)
        q.put(("done", wid, out))
    except BaseException:  # the caller re-raises it
        q.put(("error", wid, traceback.format_exc()))


def sample_chains(
    model: Callable[..., None],
    model_args: tuple,
    model_kwargs: dict[str, Any] | None = None,
    *,
    settings: NutsSettings,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
    desc: str = "NUTS",
    inverse_mass_matrix: dict[tuple[str, ...], np.ndarray] | None = None,
    init_values: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], int]:
    """Run ``chains`` NUTS chains of ``model``, in worker processes where that pays.

    Parameters
    ----------
    model
        A NumPyro model defined at module level (workers import it by name).
    model_args, model_kwargs
        Its arguments: arrays and ``None`` in ``model_args`` (traced), static options in
        ``model_kwargs``.
    settings : NutsSettings
        Warm-up, draws, chains and target acceptance (the chains run one after another in
        each worker).
    seed : int
        Chain ``c`` uses the key ``fold_in(key(seed), c)``.
    workers
        Worker processes; default: one per chain up to the CPU cores available, and none
        (in-process) on one core or when JAX's backend is not the CPU (an accelerator runs
        its chains in this process).
    progress
        A progress bar over all chains' iterations (warm-up and draws).
    desc
        Label of the progress bar.
    inverse_mass_matrix : dict, optional
        Starting variances of the diagonal metric, ``{(site,): array of the site's
        unconstrained size}``; sites left out start at 1. Warm-up adapts them as usual; a
        good start saves the long trees of the first adaptation window when the posterior
        scales differ by orders of magnitude.
    init_values : dict, optional
        Starting values (constrained) of some sites, the same in every chain; the other
        sites start at NumPyro's default (uniform in (−2, 2) on the unconstrained scale,
        different per chain).

    Returns
    -------
    samples : dict of numpy.ndarray
        Every site, shape (chains, draws, ...).
    extra : dict of numpy.ndarray
        The sampler statistics (:data:`~bayes_modirl.inference.nuts_core.STATS`), shape
        (chains, draws).
    workers : int
        The number of worker processes used (0: in-process).
    """
    from tqdm.auto import tqdm

    model_kwargs = dict(model_kwargs or {})
    chains, warmup, draws = settings.chains, settings.warmup, settings.draws
    if workers is None:
        on_cpu = jax.default_backend() == "cpu"
        workers = min(chains, available_cores()) if on_cpu else 0
        if workers < 2:
            workers = 0
    total = chains * (warmup + draws)
    bar = tqdm(total=total, desc=desc, disable=not progress, unit="it", smoothing=0.1)
    done = dict.fromkeys(range(chains), 0)

    def advance(c: int, i: int) -> None:
        bar.update(i - done[c])
        done[c] = i

    try:
        job = (seed, settings, inverse_mass_matrix, init_values)
        if workers == 0:
            results = _run_chains(
                model, model_args, model_kwargs, range(chains), *job, report=advance
            )
        else:
            results = _run_in_workers(
                model, model_args, model_kwargs, chains, workers, job, advance
            )
    finally:
        bar.close()
    per_chain = [results[c] for c in range(chains)]
    samples = {k: np.stack([p[0][k] for p in per_chain]) for k in per_chain[0][0]}
    extra = {k: np.stack([p[1][k] for p in per_chain]) for k in per_chain[0][1]}
    return samples, extra, workers


def _run_in_workers(model, model_args, model_kwargs, chains, workers, job, advance):
    """Start ``workers`` processes, each running every ``workers``-th chain; gather results."""
    cache = jax.config.jax_compilation_cache_dir  # the workers share the caller's cache
    host_args = tuple(np.asarray(a) if isinstance(a, jax.Array) else a for a in model_args)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [
        ctx.Process(
            target=_worker,
            args=(w, model, host_args, model_kwargs, range(w, chains, workers), job, q, cache),
            daemon=True,
        )
        for w in range(workers)
    ]
    results: dict[int, Any] = {}
    with _main_module_hidden():
        for p in procs:
            p.start()
    try:
        finished: set[int] = set()
        while len(finished) < workers:
            try:
                kind, who, payload = q.get(timeout=1.0)
            except queue_mod.Empty:
                dead = [w for w, p in enumerate(procs) if w not in finished and not p.is_alive()]
                if dead and q.empty():
                    raise RuntimeError(
                        f"NUTS worker process {dead[0]} exited with code "
                        f"{procs[dead[0]].exitcode} before returning its chains"
                    ) from None
                continue
            if kind == "progress":
                advance(who, payload)
            elif kind == "done":
                results.update(payload)
                finished.add(who)
            else:
                raise RuntimeError(f"NUTS worker process {who} failed:\n{payload}")
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join()
    return results


@contextlib.contextmanager
def _main_module_hidden():
    """Keep ``spawn`` from re-running the user's ``__main__`` script in the workers.

    A spawned process normally imports the parent's main script first, which re-runs a
    script without an ``if __name__ == "__main__"`` guard. The workers need nothing from it
    (the model is imported by name), so the script is hidden while they start.
    """
    main = sys.modules["__main__"]
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if k in main.__dict__}
    main.__dict__.pop("__file__", None)
    main.__spec__ = None
    try:
        yield
    finally:
        main.__dict__.pop("__spec__", None)
        main.__dict__.update(saved)
