"""Independent units of work in this process or on a Dask cluster.

The heavy commands of the package -- simulation-based calibration, the paper's sweeps,
``fit --by-subject`` -- are made of independent *units*: one simulation, one subject, one
chunk of a batch of data sets. ``map_units`` runs a function over such units either here,
one after another (no client: the package's ordinary behaviour), or on the workers of a
``distributed.Client`` (``pip install 'bayes_modirl[cluster]'``). Either way each unit's
result is handed to a callback as soon as it is finished, so callers can write results as
they arrive (and resume an interrupted run from them), and a progress bar counts the
finished units.

Reproducibility: a unit's seed is part of its arguments, fixed before anything is
scheduled, so the numbers do not depend on the number of workers, on which worker runs a
unit or on the order in which units finish. A worker that dies while running a unit has the
unit run again on another worker (Dask reschedules the tasks of a lost worker; a unit that
raises is retried ``retries`` times), and each unit's result is delivered exactly once.

Each worker process keeps its compiled programs: JAX caches them per process, and
``worker_cached`` keeps other per-process objects (a compiled sampler, Q-tables) across
the units a worker runs. When the submitting process has JAX's persistent compilation cache
on (:func:`~bayes_modirl.inference.enable_compilation_cache`; the command line always does),
workers use the same folder, so a worker started later loads the programs instead of
compiling them.

``open_client`` turns the command line's ``--workers N`` (a ``distributed.LocalCluster``
of N single-threaded worker processes) or ``--scheduler ADDRESS`` (a running scheduler) into
a client. See ``docs/cluster.md``.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

from bayes_modirl.errors import InputError

__all__ = [
    "EXTRA",
    "map_units",
    "open_client",
    "require_distributed",
    "worker_cached",
    "worker_pids",
]

EXTRA = "pip install 'bayes_modirl[cluster]'"
"""How to install the optional Dask dependencies."""

#: Environment of the worker processes of a local cluster: one thread each for the
#: libraries that would otherwise start a thread per core in every worker.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

_CACHE: OrderedDict[Hashable, Any] = OrderedDict()
_CACHE_SIZE = 8
_COMPILATION_CACHE: list[str] = []


def require_distributed(option: str = "--workers/--scheduler") -> Any:
    """Import ``distributed``, or fail with one line naming the extra that provides it.

    Parameters
    ----------
    option : str
        What needs it, for the message.

    Returns
    -------
    module
        ``distributed``.

    Raises
    ------
    InputError
        When Dask's distributed scheduler is not installed.
    """
    try:
        import distributed
    except ImportError:
        raise InputError(
            f"{option} needs Dask's distributed scheduler, which is not installed; "
            f"install the cluster extra: {EXTRA}"
        ) from None
    return distributed


@contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client for ``--workers N`` or ``--scheduler ADDRESS``; ``None`` for neither.

    Parameters
    ----------
    workers : int, optional
        Start a ``distributed.LocalCluster`` of this many worker processes, one thread
        each (:data:`WORKER_ENV`), its dashboard on a free port; it is shut down on exit.
    scheduler : str, optional
        Connect to the scheduler at this address (``tcp://host:8786``, or a scheduler
        file ending in ``.json``); the cluster is left running on exit.

    Yields
    ------
    distributed.Client or None
        ``None`` when neither is given: the work runs in this process.

    Raises
    ------
    InputError
        Both given, a number of workers below 1, Dask not installed, or a scheduler that
        cannot be reached.
    """
    if workers is not None and scheduler is not None:
        raise InputError("choose one of --workers and --scheduler")
    if workers is None and scheduler is None:
        yield None
        return
    option = "--workers" if workers is not None else "--scheduler"
    distributed = require_distributed(option)
    if workers is not None:
        if int(workers) < 1:
            raise InputError(f"--workers must be at least 1, got {workers}")
        cluster = distributed.LocalCluster(
            n_workers=int(workers),
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port: never clashes with another cluster
            env=dict(WORKER_ENV),
        )
        try:
            with distributed.Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    try:
        if str(scheduler).endswith(".json"):
            client = distributed.Client(scheduler_file=scheduler, timeout="30s")
        else:
            client = distributed.Client(scheduler, timeout="30s")
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({e})") from None
    with client:
        yield client


def worker_cached(key: Hashable, make: Callable[[], Any]) -> Any:
    """An object made once per process and reused (the last few kept, by ``key``).

    Units that need an expensive object -- a compiled sampler, say -- call this so that a
    worker makes it for its first unit and reuses it for the others. Units that
    ``map_units`` runs in this process share the objects for that call only.

    Parameters
    ----------
    key : hashable
        What identifies the object (everything it is made from).
    make : callable
        ``make()`` makes it.

    Returns
    -------
    object
    """
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    value = make()
    _CACHE[key] = value
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return value


@contextmanager
def _scoped_cache() -> Iterator[None]:
    """Objects of ``worker_cached`` kept only until the block ends (runs in this process)."""
    global _CACHE
    saved, _CACHE = _CACHE, OrderedDict()
    try:
        yield
    finally:
        _CACHE = saved


def _compilation_cache_dir() -> str | None:
    """The persistent compilation cache folder of this process, if it is on."""
    if "jax" not in sys.modules:
        return None
    import jax

    return jax.config.jax_compilation_cache_dir or None


def _run_unit(
    fn: Callable[..., Any], cache_dir: str | None, *args: Any
) -> tuple[Any, list[warnings.WarningMessage]]:
    """A unit on a worker: the submitter's compilation cache on (once), then ``fn(*args)``.

    Returns the result and the warnings the unit issued, to be issued again where the
    results arrive (as a run in that process would have issued them).
    """
    if cache_dir is not None and cache_dir not in _COMPILATION_CACHE:
        from bayes_modirl.inference import enable_compilation_cache

        enable_compilation_cache(cache_dir)
        _COMPILATION_CACHE.append(cache_dir)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = fn(*args)
    for w in caught:  # the message text is enough; a record's other parts may not pickle
        w.source = None
    return value, caught


def _reissue(caught: Sequence[warnings.WarningMessage]) -> None:
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def map_units(
    fn: Callable[..., Any],
    units: Mapping[Hashable, Sequence[Any]],
    *,
    shared: Sequence[Any] = (),
    client: Any = None,
    on_result: Callable[[Hashable, Any], None] | None = None,
    desc: str = "units",
    unit: str = "unit",
    progress: bool = True,
    initial: int = 0,
    total: int | None = None,
    retries: int = 2,
) -> dict[Hashable, Any]:
    """Run ``fn(*shared, *units[k])`` for every unit ``k``, here or on a Dask cluster.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled to the workers), deterministic given its
        arguments: every random seed must be among them.
    units : mapping of key to sequence
        Each unit's own arguments, by key (e.g. a simulation's index and seed).
    shared : sequence
        Arguments common to all units, first in every call; on a cluster they are sent to
        the workers once (``distributed.Client.scatter``), not with every unit.
    client : distributed.Client, optional
        Run the units on this client's workers; ``None`` (default) runs them here, in the
        order of ``units``.
    on_result : callable, optional
        ``on_result(k, result)``, called in this process as each unit finishes, in the
        order they finish (e.g. to write results as they arrive).
    desc, unit : str
        Label and unit name of the progress bar.
    progress : bool, default True
        Progress bar on stderr over finished units.
    initial, total : int, optional
        Units already done before this call (the bar starts there) and the bar's total
        (default ``initial + len(units)``).
    retries : int, default 2
        On a cluster, how often a unit that raises is run again before the error is
        raised here (a unit whose worker dies is run again in any case, up to Dask's
        ``distributed.scheduler.allowed-failures`` times).

    Returns
    -------
    dict
        Each unit's result, by key, in the order of ``units``.

    Raises
    ------
    Exception
        The first unit error (after its retries); the units still pending are cancelled.
    """
    from tqdm.auto import tqdm

    results: dict[Hashable, Any] = {}
    bar = tqdm(
        total=initial + len(units) if total is None else total,
        initial=initial,
        desc=desc,
        unit=unit,
        disable=not progress,
        file=sys.stderr,
    )

    def deliver(key: Hashable, value: Any) -> None:
        results[key] = value
        if on_result is not None:
            on_result(key, value)
        bar.update()

    with bar:
        if client is None:
            with _scoped_cache():
                for key, args in units.items():
                    deliver(key, fn(*shared, *args))
            return results
        distributed = require_distributed()
        # every worker holds the shared data: scattered data have no recipe, so a single
        # copy would die with its worker and take every unit that needs it along
        common = client.scatter(list(shared), hash=False, broadcast=True) if shared else []
        cache_dir = _compilation_cache_dir()
        pending = {
            client.submit(
                _run_unit, fn, cache_dir, *common, *args, retries=retries, pure=False
            ): key
            for key, args in units.items()
        }
        try:
            for future in distributed.as_completed(list(pending)):
                key = pending.pop(future)
                value, caught = future.result()
                _reissue(caught)
                deliver(key, value)
                future.release()
        finally:
            if pending:
                client.cancel(list(pending))
    return {key: results[key] for key in units}


def worker_pids(client: Any) -> Mapping[str, int]:
    """Process ids of the client's workers, by worker address (for monitoring and tests)."""
    return client.run(os.getpid)
