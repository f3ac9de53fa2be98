"""The estimators and what each supports: the one table every entry point validates against.

``fit`` (Python and CLI), :func:`~bayes_modirl.inference.api.fit_arrays` and ``fit-sparse``
look a method up here and call :func:`check_estimator` with what was asked for; an
unsupported combination is one :class:`~bayes_modirl.errors.InputError`, raised here and
nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

from bayes_modirl.errors import InputError

__all__ = ["ESTIMATORS", "SPARSE_ESTIMATORS", "Estimator", "check_estimator"]


@dataclass(frozen=True)
class Estimator:
    """What one estimator supports.

    Attributes
    ----------
    name
        The method's name (``--method``).
    eta_free
        Whether it can infer η (else η must be fixed).
    action_bias
        Whether it can fit the intrinsic action preferences.
    bias_default
        Whether the action bias is on by default when η is free.
    gamma_free
        Whether it can infer the modules' discount factors.
    single
        Whether it fits one data set (pooled, or each subject of a by-subject fit).
    hierarchical
        Whether it fits the hierarchical model.
    draws
        Whether it draws from a posterior (and takes ``draws``, ``warmup``, ``chains``).
    what
        One line on what it is.
    """

    name: str
    eta_free: bool
    action_bias: bool
    bias_default: bool
    gamma_free: bool
    single: bool
    hierarchical: bool
    draws: bool
    what: str


def _table(*rows: Estimator) -> dict[str, Estimator]:
    return {e.name: e for e in rows}


ESTIMATORS: dict[str, Estimator] = _table(
    Estimator("nuts", True, True, True, True, True, True, True, "NUTS on the NumPyro model"),
    Estimator("gridwalk", False, False, False, False, True, False, True,
              "the paper's Gridwalk on a δ-grid of the simplex (Algorithm 1)"),
    Estimator("mle", True, True, True, True, True, False, False,
              "the constrained maximum-likelihood estimate, Laplace standard errors"),
    Estimator("paper-ml", False, False, False, False, True, False, False,
              "the paper's squared-gradient ML (Eq. 20)"),
    Estimator("paper-rml", False, False, False, False, True, False, False,
              "the paper's ℓ1-regularised ML (Eq. 24)"),
    Estimator("vi", True, True, True, False, False, True, True,
              "a variational approximation of the hierarchical model, checked by PSIS"),
)  # fmt: skip
"""The estimators of ``fit`` and :func:`~bayes_modirl.inference.api.fit_arrays`."""

SPARSE_ESTIMATORS: dict[str, Estimator] = _table(
    Estimator("laplace", True, True, True, False, True, True, True,
              "draws from the Laplace approximation at the maximum-likelihood estimate; "
              "hierarchical: every walker's Laplace form under the population model"),
    Estimator("nuts", True, True, True, False, True, False, True,
              "NUTS on the sparse likelihood"),
    Estimator("mle", True, True, True, False, True, False, False,
              "the maximum-likelihood estimate alone"),
)  # fmt: skip
"""The estimators of ``fit-sparse`` (the likelihood summed over the decisions between
samples)."""


def check_estimator(
    method: str,
    *,
    eta_free: bool = False,
    action_bias: bool = False,
    gamma_free: bool = False,
    hierarchical: bool = False,
    sampler_options: bool = False,
    sparse: bool = False,
) -> Estimator:
    """The estimator ``method``, checked against what is asked of it.

    Parameters
    ----------
    method
        The method's name.
    eta_free, action_bias, gamma_free, hierarchical
        What the fit asks for: η inferred, the action bias, free discount factors, the
        hierarchical model (else a single or by-subject fit).
    sampler_options
        Whether ``draws``, ``warmup`` or ``chains`` were given.
    sparse
        Look ``method`` up among :data:`SPARSE_ESTIMATORS` (``fit-sparse``).

    Returns
    -------
    Estimator

    Raises
    ------
    InputError
        An unknown method, or one that does not support what is asked (the message names
        the methods that do).
    """
    table = SPARSE_ESTIMATORS if sparse else ESTIMATORS
    est = table.get(method)
    if est is None:
        raise InputError(f"method must be one of {', '.join(table)}; got {method!r}")

    def refuse(what: str, flag: str) -> None:
        ok = [e.name for e in table.values() if getattr(e, flag)]
        raise InputError(f"{what} is available with {', '.join(ok)}, not with {method}")

    if hierarchical and not est.hierarchical:
        refuse("a hierarchical fit (--hierarchical)", "hierarchical")
    if not hierarchical and not est.single:
        refuse(
            f"{method} is for hierarchical fits (--hierarchical); a single or by-subject fit",
            "single",
        )
    if eta_free and not est.eta_free:
        raise InputError(
            f"--method {method} needs a fixed --eta NUMBER (it takes a fixed eta, as in the "
            "paper's experiments)"
        )
    if action_bias and not est.action_bias:
        refuse("the action bias (--action-bias)", "action_bias")
    if gamma_free and not est.gamma_free:
        fixed = " (Gridwalk is a fixed-gamma method)" if method == "gridwalk" else ""
        ok = [e.name for e in table.values() if e.gamma_free]
        raise InputError(
            f"a free gamma (--gamma free) is inferred with {' and '.join(ok)}, not with "
            f"{method}{fixed}; fix gamma (--gamma 0.9,0.8,0.95) to use {method}"
        )
    if sampler_options and not est.draws:
        ok = [e.name for e in table.values() if e.draws]
        raise InputError(f"--draws/--warmup/--chains apply to {', '.join(ok)}, not {method}")
    return est
