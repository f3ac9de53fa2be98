"""Unit Q-tables as smooth functions of each module's discount factor γ.

A module's MDP (transitions and unit rewards, :func:`~bayes_modirl.world.qtables.module_mdps`)
does not depend on γ, so its unit Q-table is a function ``Q⁽ⁿ⁾(γ)`` of its own discount
factor alone. :func:`gamma_qtables` solves every module exactly by value iteration on a grid
of :data:`GRID_SIZE` values of γ spanning :data:`GAMMA_RANGE` and fits a cubic spline
(not-a-knot) to every entry ``Q⁽ⁿ⁾(s, a)`` as a function of the log-horizon
``u = -log(1 - γ)`` (the log of the effective horizon ``1 / (1 - γ)``), on a grid uniform
in ``u``. :func:`~bayes_modirl.inference.gamma_splines.q_at_gamma` evaluates the spline
with JAX, so the NumPyro model can differentiate the Q-values with respect to γ; the spline
is twice continuously differentiable in γ.

Why the log-horizon: a per-step reward (avoid, stay-on) makes the Q-values grow like the
horizon ``1 / (1 - γ)``, which is steep in γ near 1; in ``u`` they are close to linear. With
24 knots on [0.5, 0.99] the largest interpolation error at off-grid γ, against exact value
iteration, is 0.1 % of the module's value range (the walkway: a kink where the greedy policy
changes), against 2-400 % for a spline in γ and 1-3 % for one in the horizon itself
(measured in ``docs/discount_factors.md``).

The grid is cached beside the Q-tables (:func:`~bayes_modirl.world.qtables.default_cache_dir`),
named by the world's configuration with its γ left out (the MDPs do not depend on it) and by
the grid.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bayes_modirl.inference.gamma_splines import GammaSplines, log_horizon
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.mdp import value_iteration
from bayes_modirl.world.qtables import (
    QTables,
    _atomic_savez,
    _stack_padded,
    default_cache_dir,
    module_mdps,
)

__all__ = [
    "GAMMA_RANGE",
    "GRID_SIZE",
    "GammaQTables",
    "gamma_qtables",
]

GAMMA_RANGE: tuple[float, float] = (0.5, 0.99)
"""Default range of a free γ: the grid of :func:`gamma_qtables` and the uniform prior."""

GRID_SIZE: int = 24
"""Default number of spline knots (uniform in the log-horizon)."""


@dataclass(frozen=True)
class GammaQTables(GammaSplines):
    """Unit Q-tables of every module on a γ grid, with their cubic splines.

    The splines (:class:`~bayes_modirl.inference.gamma_splines.GammaSplines`: the grid and
    the coefficients, all that inference sees) with the exact tables and the modules.

    Attributes
    ----------
    gammas, coefficients
        The grid (G,) and the spline coefficients (N, G - 1, 4, S, A), as in
        :class:`~bayes_modirl.inference.gamma_splines.GammaSplines`.
    values
        Exact Q-tables on the grid, shape (N, G, S, A), zero-padded in S like
        :class:`~bayes_modirl.world.qtables.QTables`.
    names
        Module names, in order.
    sizes
        States of each module.
    config
        The world configuration (its γ is irrelevant), or ``None``.
    """

    values: np.ndarray
    names: tuple[str, ...]
    sizes: tuple[int, ...]
    config: WorldConfig | None = None

    def qtables(self, gamma: np.ndarray | float) -> QTables:
        """:class:`~bayes_modirl.world.qtables.QTables` of the spline at γ (N,) or scalar."""
        return QTables(
            self.interpolate(gamma),
            self.config,
            "value-iteration (spline in gamma)",
            names=self.names,
            sizes=self.sizes,
        )


def _grid(low: float, high: float, size: int) -> np.ndarray:
    u = np.linspace(log_horizon(low), log_horizon(high), size)
    return -np.expm1(-u)


def compute_gamma_qtables(
    cfg: WorldConfig,
    *,
    low: float = GAMMA_RANGE[0],
    high: float = GAMMA_RANGE[1],
    size: int = GRID_SIZE,
) -> GammaQTables:
    """Solve every module on the γ grid and fit the splines, without the cache.

    Parameters
    ----------
    cfg
        World configuration (its modules' γ are not used).
    low, high
        Range of the grid, ``0 < low < high < 1``.
    size
        Number of knots (at least 4).

    Returns
    -------
    GammaQTables
    """
    from scipy.interpolate import CubicSpline

    if not (0.0 < low < high < 1.0) or size < 4:
        raise ValueError("the gamma grid needs 0 < low < high < 1 and at least 4 knots")
    gammas = _grid(low, high, size)
    n_states = max(cfg.module_states)
    values, coefficients = [], []
    for mdp in module_mdps(cfg):
        q = np.stack([value_iteration(dataclasses.replace(mdp, gamma=float(g))) for g in gammas])
        spline = CubicSpline(log_horizon(gammas), q, axis=0)  # c: (4, G - 1, S, A)
        values.append(q)
        coefficients.append(np.moveaxis(spline.c, 0, 1))
    return GammaQTables(
        gammas=gammas,
        coefficients=_stack_padded(coefficients, n_states, (2,)),
        values=_stack_padded(values, n_states, (1,)),
        names=cfg.module_names,
        sizes=tuple(int(n) for n in cfg.module_states),
        config=cfg,
    )


def _grid_key(cfg: WorldConfig, low: float, high: float, size: int) -> str:
    payload = json.dumps(
        {"world": cfg.with_gamma(0.5).key(), "grid": [low, high, size]}, sort_keys=True
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def gamma_qtables(
    cfg: WorldConfig | None = None,
    *,
    low: float = GAMMA_RANGE[0],
    high: float = GAMMA_RANGE[1],
    size: int = GRID_SIZE,
    cache_dir: Path | str | None = None,
    use_cache: bool = True,
) -> GammaQTables:
    """Q-tables of a world on a γ grid with their splines, read from or written to the cache.

    Parameters
    ----------
    cfg
        World configuration (default :class:`WorldConfig()`); its γ are not used.
    low, high
        Range of the grid (default :data:`GAMMA_RANGE`).
    size
        Number of knots (default :data:`GRID_SIZE`).
    cache_dir
        Cache folder (default :func:`~bayes_modirl.world.qtables.default_cache_dir`).
    use_cache
        If False, compute without reading or writing the cache.

    Returns
    -------
    GammaQTables
        ``values`` (N, G, S, A) and ``coefficients`` (N, G - 1, 4, S, A).
    """
    cfg = cfg or WorldConfig()
    if not use_cache:
        return compute_gamma_qtables(cfg, low=low, high=high, size=size)
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"qgamma-{_grid_key(cfg, low, high, size)}.npz"
    if path.exists():
        try:
            with np.load(path) as z:
                return GammaQTables(
                    gammas=z["gammas"],
                    coefficients=z["coefficients"],
                    values=z["values"],
                    names=cfg.module_names,
                    sizes=tuple(int(n) for n in cfg.module_states),
                    config=cfg,
                )
        except (OSError, KeyError, ValueError):
            pass  # unreadable: compute again
    tables = compute_gamma_qtables(cfg, low=low, high=high, size=size)
    _atomic_savez(
        path, gammas=tables.gammas, values=tables.values, coefficients=tables.coefficients
    )
    return tables
