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

from bayes_modirl.errors import InputError
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.mdp import ModuleMDP, estimate_mdp, q_learning, value_iteration

Solver = Literal["value-iteration", "q-learning", "sarsa"]


@dataclass(frozen=True)
class QTables:
    """Unit Q-tables ``Q₁⁽ⁿ⁾(s, a)`` of every module.

    Modules may have different numbers of states; ``values`` is then zero-padded to the
    largest, and :attr:`n_states` gives each module's own.

    Attributes
    ----------
    values
        Shape (N, S, A): module × state × action (S the largest module's state count).
    config
        The world configuration they were computed for; ``None`` for tables brought from
        elsewhere (:func:`~bayes_modirl.workflow.io.read_qtables_csv`).
    solver
        Which solver produced them.
    transitions
        Estimated transition models, shape (N, A, S, S) (None for tables loaded without them).
    names
        Module names, in order (default: the configuration's).
    sizes
        States of each module (default: the configuration's).
    """

    values: np.ndarray
    config: WorldConfig | None
    solver: str = "value-iteration"
    transitions: np.ndarray | None = None
    names: tuple[str, ...] | None = None
    sizes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.names is None:
            if self.config is None:
                raise ValueError("QTables without a configuration need module names")
            object.__setattr__(self, "names", self.config.module_names)
        if self.sizes is None:
            sizes = (
                self.config.module_states
                if self.config is not None
                else (self.values.shape[1],) * len(self.names)
            )
            object.__setattr__(self, "sizes", tuple(int(n) for n in sizes))
        object.__setattr__(self, "names", tuple(self.names))
        if self.values.ndim != 3 or self.values.shape[0] != len(self.names):
            raise ValueError(
                f"values must have shape (N={len(self.names)}, S, A), got {self.values.shape}"
            )

    @property
    def modules(self) -> tuple[str, ...]:
        """Module names, in order."""
        return self.names  # type: ignore[return-value]

    @property
    def n_states(self) -> tuple[int, ...]:
        """Number of states of each module, in order."""
        return self.sizes  # type: ignore[return-value]

    @property
    def n_actions(self) -> int:
        """Number of actions ``A``."""
        return int(self.values.shape[2])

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
        if states.size and (states.min() < 0 or np.any(states.max(axis=0) >= self.n_states)):
            raise ValueError(f"state indices must lie below each module's size {self.n_states}")
        return self.values[np.arange(n), states]

    def state_values(self) -> np.ndarray:
        """Unit value functions ``V₁⁽ⁿ⁾(s) = max_a Q₁⁽ⁿ⁾(s, a)``, shape (N, S) (zero-padded)."""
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


def _stack_padded(arrays: list[np.ndarray], size: int, axes: tuple[int, ...]) -> np.ndarray:
    """Stack arrays after zero-padding the given axes to ``size``."""
    out = []
    for a in arrays:
        pad = [(0, 0)] * a.ndim
        for ax in axes:
            pad[ax] = (0, size - a.shape[ax])
        out.append(np.pad(a, pad))
    return np.stack(out)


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
    size = max(cfg.module_states)
    if solver == "value-iteration":
        mdps = module_mdps(cfg)
        q = _stack_padded([value_iteration(m) for m in mdps], size, (0,))
        t = _stack_padded([m.transitions for m in mdps], size, (1, 2))
        return QTables(q, cfg, solver, t)
    if solver in ("q-learning", "sarsa"):
        q = _stack_padded(
            [q_learning(m, cfg, rule=solver, seed=seed + i) for i, m in enumerate(cfg.modules)],
            size,
            (0,),
        )
        return QTables(q, cfg, solver, None)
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
            try:
                stored = WorldConfig.from_dict(json.loads(str(z["config"])))
            except (InputError, ValueError, TypeError):
                stored = None  # a module type not registered in this process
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
