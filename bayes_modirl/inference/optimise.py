"""One helper for the package's quasi-Newton searches: SciPy's L-BFGS-B on a value and its
gradient.

The sparse likelihood's maximum (:func:`~bayes_modirl.inference.latent.fit_latent_map`),
the cohort's per-subject Laplace centres (:func:`~bayes_modirl.inference.cohort.subject_laplace`)
and the gait sway's search (``fit_sparse``'s ``estimate_sway``) all call :func:`lbfgs`,
with one rule for a search that cannot leave its start.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import OptimizeResult, minimize

from bayes_modirl.errors import FitError

__all__ = ["FLOAT32_FTOL", "FLOAT64_FTOL", "StuckSearch", "lbfgs"]

#: The searches' stopping rule on the value: a relative reduction per iteration below
#: float32's resolution. The objectives are float32 JAX programs, so smaller reductions
#: are rounding; SciPy's default (2.2e-9) keeps a search going there for tens of
#: evaluations that move the estimate by less than the objective can tell.
FLOAT32_FTOL = float(np.finfo(np.float32).eps)

#: SciPy's own default (``1e7`` float64 resolutions), for objectives computed in float64.
FLOAT64_FTOL = 1e7 * float(np.finfo(np.float64).eps)


class StuckSearch(FitError):
    """A search that stopped at its start, or where its value or gradient is not finite
    (:func:`lbfgs` with ``must_move``); ``value`` is the objective where it stopped."""

    def __init__(self, message: str, value: float) -> None:
        super().__init__(message)
        self.value = value


def lbfgs(
    objective: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    *,
    maxiter: int | None = None,
    ftol: float = FLOAT32_FTOL,
    must_move: bool = False,
) -> OptimizeResult:
    """Minimise ``objective`` by L-BFGS-B from ``x0``.

    Parameters
    ----------
    objective
        ``x (K,) -> (value, gradient (K,))``.
    x0
        The start, shape (K,).
    maxiter
        Most iterations (SciPy's default when ``None``).
    ftol
        Stop when the value's relative reduction in an iteration is at most this
        (default :data:`FLOAT32_FTOL`).
    must_move
        Raise :class:`StuckSearch` (a :class:`~bayes_modirl.errors.FitError`) where the
        search stopped at its start with a gradient that says it should not have (a value
        or gradient that is not finite, or a line search that failed at the first step):
        the estimate would be the start. A start where SciPy finds no relative reduction
        of the value left (converged) is not stuck.

    Returns
    -------
    scipy.optimize.OptimizeResult
    """
    options: dict[str, float] = {"ftol": ftol}
    if maxiter is not None:
        options["maxiter"] = maxiter
    res = minimize(objective, x0, jac=True, method="L-BFGS-B", options=options)
    if must_move:
        g = np.asarray(res.jac, float)
        # stopped at the start by its line search with a gradient that is not small; a
        # start that SciPy calls converged (no relative reduction of the value left, as
        # at a warm start already at the optimum within the float32 objective's
        # precision, where a steep direction keeps a gradient) is an estimate
        moved = not np.allclose(res.x, x0, rtol=0, atol=1e-9)
        stuck = not moved and res.status != 0 and not np.all(np.abs(g) < 1e-3)
        if not np.isfinite(res.fun) or not np.all(np.isfinite(g)) or stuck:
            raise StuckSearch(
                f"the maximum-likelihood search did not leave its start ({res.message}; "
                f"log likelihood {-float(res.fun):.6g}, largest gradient "
                f"{np.max(np.abs(g)):.3g})",
                float(res.fun),
            )
    return res
