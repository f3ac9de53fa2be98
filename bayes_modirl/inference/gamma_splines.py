"""Unit Q-tables as cubic splines in the discount factor γ, as arrays.

A free γ per module needs every module's unit Q-table at any γ in a range, differentiable in
γ. The world layer computes the tables on a grid of γ, uniform in the log-horizon
``u = −log(1 − γ)``, and fits a cubic spline through them per state and action; inference
sees only the grid and the splines' coefficients (:class:`GammaSplines`) and evaluates them
with :func:`q_at_gamma`.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "FreeGamma",
    "GammaSplines",
    "features_at",
    "free_gamma_attrs",
    "log_horizon",
    "q_at_gamma",
]


def log_horizon(gamma: np.ndarray | float) -> np.ndarray:
    """The log-horizon ``u = -log(1 - γ)``, the spline's variable (any shape)."""
    return -np.log1p(-np.asarray(gamma, dtype=float))


def q_at_gamma(
    coefficients: ArrayLike, knots: ArrayLike, gamma: ArrayLike, *, xp: ModuleType | None = None
) -> Any:
    """Evaluate the splines of :class:`GammaSplines` at one γ per module.

    Differentiable in ``gamma`` under JAX (the default ``xp``); ``xp=numpy`` evaluates
    with NumPy. γ outside the grid is extrapolated with the end intervals' cubics.

    Parameters
    ----------
    coefficients : array_like, shape (N, G - 1, 4, S, A)
        Spline coefficients (:attr:`GammaSplines.coefficients`).
    knots : array_like, shape (G,)
        Knots in the log-horizon (:attr:`GammaSplines.knots`).
    gamma : array_like, shape (N,)
        One discount factor per module.
    xp : module, optional
        The array namespace (default :mod:`jax.numpy`).

    Returns
    -------
    array, shape (N, S, A)
        The unit Q-table of every module at its γ.
    """
    if xp is None:
        import jax.numpy as xp
    knots = xp.asarray(knots)
    u = -xp.log1p(-xp.asarray(gamma))
    k = xp.clip(xp.searchsorted(knots, u, side="right") - 1, 0, knots.shape[0] - 2)
    du = u - knots[k]  # (N,)
    coefficients = xp.asarray(coefficients)
    c = coefficients[xp.arange(coefficients.shape[0]), k]  # (N, 4, S, A)
    du = du[:, None, None]
    return ((c[:, 0] * du + c[:, 1]) * du + c[:, 2]) * du + c[:, 3]


def features_at(
    gamma_tables: tuple[ArrayLike, ArrayLike], states: ArrayLike, gamma: ArrayLike
) -> np.ndarray:
    """The unit Q-values of module states at one γ per module, by the NumPy spline.

    Parameters
    ----------
    gamma_tables : (array_like, array_like)
        Knots (G,) and coefficients (N, G - 1, 4, S, A) (:meth:`GammaSplines.spline_arrays`).
    states : array_like of int, shape (T, N)
        Module state indices of every step.
    gamma : array_like, shape (N,)
        One discount factor per module.

    Returns
    -------
    numpy.ndarray, shape (T, N, A)
    """
    knots, coefficients = (np.asarray(x, float) for x in gamma_tables)
    tables = q_at_gamma(coefficients, knots, np.asarray(gamma, float), xp=np)  # (N, S, A)
    states = np.asarray(states).astype(np.int64)
    return tables[np.arange(tables.shape[0])[None, :], states]


@dataclass(frozen=True)
class GammaSplines:
    """Every module's unit Q-table as a cubic spline in γ.

    Attributes
    ----------
    gammas
        The grid, shape (G,), uniform in the log-horizon ``-log(1 - γ)``.
    coefficients
        Spline coefficients, shape (N, G - 1, 4, S, A): on interval ``k`` the table is
        ``sum_j c[n, k, j] (u - u_k) ** (3 - j)``.
    """

    gammas: np.ndarray
    coefficients: np.ndarray

    @property
    def knots(self) -> np.ndarray:
        """The knots in the log-horizon, shape (G,)."""
        return log_horizon(self.gammas)

    @property
    def low(self) -> float:
        """Smallest γ of the grid."""
        return float(self.gammas[0])

    @property
    def high(self) -> float:
        """Largest γ of the grid."""
        return float(self.gammas[-1])

    @property
    def n_actions(self) -> int:
        """Number of actions ``A``."""
        return int(self.coefficients.shape[-1])

    def interpolate(self, gamma: np.ndarray | float) -> np.ndarray:
        """Spline Q-tables at one γ per module (NumPy), shape (N, S, A).

        Parameters
        ----------
        gamma
            Shape (N,) (or a scalar for all modules), inside ``[low, high]``.
        """
        gamma = np.broadcast_to(np.asarray(gamma, float), (self.coefficients.shape[0],))
        self._check_range(gamma)
        return np.asarray(q_at_gamma(self.coefficients, self.knots, gamma, xp=np))

    def spline_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Knots (G,) and coefficients (N, G - 1, 4, S, A): the arguments of :func:`q_at_gamma`."""
        return self.knots, self.coefficients

    def _check_range(self, gamma: np.ndarray) -> None:
        from bayes_modirl.errors import InputError

        if np.any(gamma < self.low - 1e-12) or np.any(gamma > self.high + 1e-12):
            raise InputError(
                f"gamma must lie in the grid's range [{self.low}, {self.high}], got "
                f"{np.round(gamma, 4).tolist()}"
            )


@dataclass(frozen=True)
class FreeGamma:
    """The data and prior of a fit that infers every module's discount factor.

    Attributes
    ----------
    tables : GammaSplines
        The Q-tables as splines in γ (built by the world layer's ``gamma_qtables``).
    states : numpy.ndarray of int, shape (T, N)
        Module state indices of every step (the data, instead of features).
    range : (float, float), optional
        Range of the uniform prior of γ; default the spline grid's range.
    """

    tables: GammaSplines
    states: Any
    range: tuple[float, float] | None = None

    @classmethod
    def given(
        cls, tables: GammaSplines | None, states: Any, gamma_range: tuple[float, float] | None
    ) -> FreeGamma | None:
        """The free γ of flat options (``gamma_tables``, ``states``, ``gamma_range``), or
        ``None`` without tables; states without tables are an error."""
        if tables is None:
            if states is not None:
                from bayes_modirl.errors import InputError

                raise InputError(
                    "states are the data of a free-gamma fit; give gamma_tables as well"
                )
            return None
        return cls(tables, states, gamma_range)


def free_gamma_attrs(tables: GammaSplines, low: float, high: float) -> dict[str, Any]:
    """Root attributes of a fit with free γ: the prior's range and the spline grid."""
    return {"gamma": "free", "gamma_low": low, "gamma_high": high, "gamma_grid": tables.gammas}
