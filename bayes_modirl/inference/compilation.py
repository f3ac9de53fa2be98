"""JAX's persistent compilation cache, for short-lived processes such as the CLI.

A fresh Python process compiles each sampler again (seconds for NUTS). With the persistent
cache on, compiled programs are stored on disk and a later process with the same shapes,
settings, JAX version, device and XLA flags loads them instead. Nothing here runs at import
time; call :func:`enable_compilation_cache` once, before the first fit.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["enable_compilation_cache"]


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
