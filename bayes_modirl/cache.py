"""Where the package keeps its cache: one folder in the user's cache directory.

Two things are cached, each in its own subfolder of :func:`cache_dir`:

* ``qtables/`` — unit Q-tables, one compressed ``.npz`` file per world configuration
  (:func:`bayes_modirl.world.qtables.load_qtables`; the default world's take under a second
  to compute);
* ``jax/`` — JAX's persistent compilation cache, compiled samplers reused by later processes
  (:func:`bayes_modirl.inference.enable_compilation_cache`).

The folder is the platform's user cache folder (via ``platformdirs``: ``~/.cache/bayes_modirl``
on Linux, honouring ``$XDG_CACHE_HOME``; ``~/Library/Caches/bayes_modirl`` on macOS;
``%LOCALAPPDATA%\\bayes_modirl\\Cache`` on Windows), or ``$BAYES_MODIRL_CACHE`` where that is
set. Nothing is ever written into the installed package or the current folder. Everything in
the cache can be deleted at any time (``bayes-modirl cache clear``); it is made again on use.

This module is small and imports nothing of the package, so every layer may use it.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import platformdirs

__all__ = [
    "CACHE_ENV",
    "SUBFOLDERS",
    "CacheEntry",
    "cache_dir",
    "cache_info",
    "clear_cache",
    "format_size",
    "jax_cache_dir",
    "qtables_cache_dir",
]

#: Environment variable that overrides the cache folder.
CACHE_ENV = "BAYES_MODIRL_CACHE"
#: The subfolders the package writes, and what each holds.
SUBFOLDERS = {"qtables": "unit Q-tables (.npz)", "jax": "JAX compiled programs"}


def cache_dir() -> Path:
    """The package's cache folder: ``$BAYES_MODIRL_CACHE`` or the user cache folder.

    Returns
    -------
    pathlib.Path
        An absolute path; it need not exist yet (it is created when something is cached).
    """
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser().resolve()
    return platformdirs.user_cache_path("bayes_modirl", appauthor=False)


def qtables_cache_dir() -> Path:
    """Folder of cached unit Q-tables: ``<cache_dir>/qtables``."""
    return cache_dir() / "qtables"


def jax_cache_dir() -> Path:
    """Folder of JAX's persistent compilation cache: ``<cache_dir>/jax``."""
    return cache_dir() / "jax"


@dataclass(frozen=True)
class CacheEntry:
    """One subfolder of the cache.

    Attributes
    ----------
    name
        Subfolder name (a key of :data:`SUBFOLDERS`).
    path
        Its path.
    description
        What it holds.
    files
        Number of files in it (0 if it does not exist).
    bytes
        Their total size in bytes.
    """

    name: str
    path: Path
    description: str
    files: int
    bytes: int


def _size(folder: Path) -> tuple[int, int]:
    files = [f for f in folder.rglob("*") if f.is_file()] if folder.is_dir() else []
    return len(files), sum(f.stat().st_size for f in files)


def cache_info() -> list[CacheEntry]:
    """What the cache holds, one :class:`CacheEntry` per subfolder the package writes."""
    root = cache_dir()
    return [
        CacheEntry(name, root / name, text, *_size(root / name))
        for name, text in SUBFOLDERS.items()
    ]


def clear_cache() -> list[CacheEntry]:
    """Delete everything the package has cached.

    Only the subfolders of :data:`SUBFOLDERS` are removed (so a ``$BAYES_MODIRL_CACHE`` that
    points at a folder holding other files loses none of them); the cache folder itself is
    removed too when that leaves it empty.

    Returns
    -------
    list of CacheEntry
        What was removed (as :func:`cache_info` reported it just before).
    """
    before = cache_info()
    for entry in before:
        if entry.path.is_symlink() or entry.path.is_file():
            entry.path.unlink()
        elif entry.path.is_dir():
            shutil.rmtree(entry.path)
    root = cache_dir()
    if root.is_dir() and not any(root.iterdir()):
        root.rmdir()
    return before


def format_size(n: int) -> str:
    """A byte count for people: ``"512 B"``, ``"12.3 KiB"``, ``"4.5 MiB"``, ``"1.2 GiB"``."""
    if n < 1024:
        return f"{n} B"
    units = ("KiB", "MiB", "GiB")
    size, i = n / 1024, 0
    while size >= 1024 and i < len(units) - 1:
        size, i = size / 1024, i + 1
    return f"{size:.1f} {units[i]}"
