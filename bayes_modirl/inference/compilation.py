"""JAX's compiled programs: the persistent cache, for short-lived processes such as the
CLI, and a bound on how many one process keeps.

A fresh Python process compiles each sampler again (seconds for NUTS). With the persistent
cache on, compiled programs are stored on disk and a later process with the same shapes,
settings, JAX version, device and XLA flags loads them instead. Nothing here runs at import
time; call :func:`enable_compilation_cache` once, before the first fit.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["MAX_PROGRAMS", "enable_compilation_cache", "release_compiled_programs"]

#: Programs a process may compile before :func:`release_compiled_programs` drops them all.
#: Each compiled program holds a few memory mappings; XLA's CPU compiler fails ("Failed to
#: materialize symbols") once a process passes the kernel's limit (``vm.max_map_count``,
#: 65530 by default), which thousands of programs reach.
MAX_PROGRAMS = 1000

_compiled = [0]  # programs lowered since the last release
_listening = [False]


def _count(event: str, duration: float, **kwargs: object) -> None:
    if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
        _compiled[0] += 1


def enable_compilation_cache(directory: str | os.PathLike[str] | None = None) -> Path:
    """Store compiled JAX programs on disk and reuse them across processes.

    Parameters
    ----------
    directory : path, optional
        Cache folder. Default: ``jax/`` in the package's user cache folder
        (:func:`bayes_modirl.cache.jax_cache_dir`, e.g. ``~/.cache/bayes_modirl/jax``, or
        ``$BAYES_MODIRL_CACHE/jax``).

    Returns
    -------
    pathlib.Path
        The cache folder (created if needed).
    """
    if directory is None:
        from bayes_modirl.cache import jax_cache_dir

        directory = jax_cache_dir()
    path = Path(directory).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path


def release_compiled_programs(limit: int = MAX_PROGRAMS) -> bool:
    """Drop JAX's compiled programs (``jax.clear_caches()``) once more than ``limit`` have
    been compiled since the last drop; below it, keep them, so that the next fit of the
    same shapes compiles nothing.

    The first call starts the count (a listener on JAX's compile events).

    Returns
    -------
    bool
        Whether the programs were dropped.
    """
    if not _listening[0]:
        jax.monitoring.register_event_duration_secs_listener(_count)
        _listening[0] = True
    if _compiled[0] <= limit:
        return False
    jax.clear_caches()
    _compiled[0] = 0
    return True
