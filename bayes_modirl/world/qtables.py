"""Unit Q-tables of all modules, computed once per world configuration and cached.

The cache is a compressed ``.npz`` file named by :meth:`WorldConfig.key`, so a changed
configuration (or a new :data:`~bayes_modirl.world.config.MODEL_VERSION`) never reads a stale
table. The default folder is ``qtables/`` in the user's cache folder (:func:`default_cache_dir`,
:mod:`bayes_modirl.cache`; ``BAYES_MODIRL_CACHE`` moves it).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.mdp import ModuleMDP, estimate_mdp, q_learning, value_iteration

Solver = Literal["value-iteration", "q-learning", "sarsa"]


@dataclass(frozen=True)
class QTables:
    """Unit Q-tables ``Q₁⁽ⁿ⁾(s, a)`` of every module.

    Attributes
    ----------
    values
        Shape (N, S, A): module × state × action.
    config
        The world configuration they were computed for.
    solver
        Which solver produced them.
    transitions
        Estimated transition models, shape (N, A, S, S) (None for tables loaded without them).
    """

    values: np.ndarray
    config: WorldConfig
    solver: str = "value-iteration"
    transitions: np.ndarray | None = None

    @property
    def modules(self) -> tuple[str, ...]:
        """Module names, in order."""
        return self.config.modules

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, S, A)."""
        n, s, a = self.values.shape
        return n, s, a

    def features(self, states: np.ndarray) -> np.ndarray:
        """Feature tensor ``F[t, n, a] = Q₁⁽ⁿ⁾(s_t⁽ⁿ⁾, a)``: the input of every estimator.

        Parameters
        ----------
        states
            Module state indices, shape (T, N) int.

        Returns
        -------
        numpy.ndarray
            Shape (T, N, A).
        """
        states = np.asarray(states)
        n = self.values.shape[0]
        if states.ndim != 2 or states.shape[1] != n:
            raise ValueError(f"states must have shape (T, {n}), got {states.shape}")
        return self.values[np.arange(n), states]

    def state_values(self) -> np.ndarray:
        """Unit value functions ``V₁⁽ⁿ⁾(s) = max_a Q₁⁽ⁿ⁾(s, a)``, shape (N, S)."""
        return self.values.max(axis=2)


def default_cache_dir() -> Path:
    """Folder of cached Q-tables: ``qtables/`` in the user cache (:mod:`bayes_modirl.cache`).

    That is ``$BAYES_MODIRL_CACHE/qtables`` where the variable is set, else for example
    ``~/.cache/bayes_modirl/qtables``; never a folder inside the installed package.
    """
    from bayes_modirl.cache import qtables_cache_dir

    return qtables_cache_dir()


def module_mdps(cfg: WorldConfig) -> list[ModuleMDP]:
    """Estimate every module's MDP (seeded by ``cfg.mc_seed``), in module order."""
    rng = np.random.default_rng(cfg.mc_seed)
    return [estimate_mdp(m, cfg, rng) for m in cfg.modules]


def compute_qtables(cfg: WorldConfig, solver: Solver = "value-iteration", seed: int = 0) -> QTables:
    """Compute unit Q-tables without touching the cache.

    Parameters
    ----------
    cfg
        World configuration.
    solver
        ``"value-iteration"`` on the Monte Carlo model (default), or ``"q-learning"`` /
        ``"sarsa"`` from sampled experience (see :func:`~bayes_modirl.world.mdp.q_learning`).
    seed
        Seed of the learning solvers (value iteration uses ``cfg.mc_seed``).
    """
    if solver == "value-iteration":
        mdps = module_mdps(cfg)
        q = np.stack([value_iteration(m) for m in mdps])
        t = np.stack([m.transitions for m in mdps])
        return QTables(q, cfg, solver, t)
    if solver in ("q-learning", "sarsa"):
        q = np.stack(
            [q_learning(m, cfg, rule=solver, seed=seed + i) for i, m in enumerate(cfg.modules)]
        )
        return QTables(q, cfg, solver, None)
    from bayes_modirl.errors import InputError

    raise InputError(f"unknown solver {solver!r}; expected value-iteration, q-learning or sarsa")


def load_qtables(
    cfg: WorldConfig | None = None, *, cache_dir: Path | str | None = None, use_cache: bool = True
) -> QTables:
    """Unit Q-tables of a configuration by value iteration, read from or written to the cache.

    Parameters
    ----------
    cfg
        World configuration (default: :class:`WorldConfig()`).
    cache_dir
        Cache folder (default :func:`default_cache_dir`).
    use_cache
        If False, compute and return without reading or writing the cache.

    Returns
    -------
    QTables
        With ``values`` of shape (N, S, A) and ``transitions`` (N, A, S, S).
    """
    cfg = cfg or WorldConfig()
    if not use_cache:
        return compute_qtables(cfg)
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"qtables-{cfg.key()}.npz"
    if path.exists():
        with np.load(path) as z:
            stored = WorldConfig.from_dict(json.loads(str(z["config"])))
            if stored == cfg:
                return QTables(z["values"], cfg, str(z["solver"]), z["transitions"])
    tables = compute_qtables(cfg)
    _atomic_savez(
        path,
        values=tables.values,
        transitions=tables.transitions.astype(np.float32),
        config=json.dumps(cfg.to_dict(), sort_keys=True),
        solver=tables.solver,
    )
    return tables


def _atomic_savez(path: Path, **arrays: object) -> None:
    """Write an ``.npz`` next to its destination and rename it into place."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    except OSError:
        return  # read-only location: the tables are simply not cached
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
