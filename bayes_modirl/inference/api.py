"""One array-level entry point for every estimator: :func:`fit_arrays`.

The workflow layer (files, subjects, the CLI) calls this function once per fit; it chooses
the estimator, checks the arguments once, times the fit and summarises it in the JSON
schema's per-fit shape.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import xarray as xr

from bayes_modirl.errors import InputError
from bayes_modirl.inference._datatree import fit_attrs, point_datatree
from bayes_modirl.inference._validate import check_alpha, check_data, check_eta, check_modules
from bayes_modirl.inference.estimators import ESTIMATORS, check_estimator
from bayes_modirl.inference.gamma_splines import FreeGamma, free_gamma_attrs
from bayes_modirl.inference.gridwalk import gridwalk_arguments, run_gridwalk
from bayes_modirl.inference.heldout import heldout_by_trial
from bayes_modirl.inference.identifiability import identifiability_problems, warn_identifiability
from bayes_modirl.inference.mle import fit_mle
from bayes_modirl.inference.nuts import nuts_arguments, run_nuts
from bayes_modirl.inference.paper_ml import fit_paper_ml
from bayes_modirl.inference.point import PointEstimate
from bayes_modirl.inference.summary import DEFAULT_CI_PROB, summarize

__all__ = ["GAMMA_METHODS", "METHODS", "FitResult", "check_gamma_method", "fit_arrays"]

Method = Literal["nuts", "gridwalk", "mle", "paper-ml", "paper-rml"]
METHODS: tuple[str, ...] = tuple(k for k, e in ESTIMATORS.items() if e.single)
"""Estimators known to :func:`fit_arrays` (those of :data:`ESTIMATORS` that fit one data
set)."""

GAMMA_METHODS: tuple[str, ...] = tuple(k for k, e in ESTIMATORS.items() if e.gamma_free)
"""Estimators that can infer the modules' discount factors (``gamma_tables=...``)."""


@dataclass(frozen=True)
class FitResult:
    """The outcome of one fit.

    Attributes
    ----------
    method : str
        The estimator (one of :data:`METHODS`).
    modules : tuple of str
        Module names, in order.
    summary : dict
        The JSON schema's per-fit object without ``subject`` and ``seconds``: ``n_steps``,
        ``weights`` (``mean``, ``sd``, ``hdi_low``, ``hdi_high``), ``eta`` (or ``None``
        when fixed), ``beta``, ``diagnostics`` (see :mod:`bayes_modirl.inference.summary`).
    seconds : float
        Wall-clock time of the fit and its summary.
    datatree : xarray.DataTree
        The posterior (samplers) or the point estimate (optimisers), with the data and the
        configuration; ready for ``to_netcdf``.
    point : PointEstimate or None
        The point estimate, for the optimisers.
    """

    method: str
    modules: tuple[str, ...]
    summary: dict[str, Any]
    seconds: float
    datatree: xr.DataTree
    point: PointEstimate | None = None


def check_gamma_method(method: str) -> None:
    """Refuse a free γ with an estimator that cannot infer it (:func:`check_estimator`).

    Raises
    ------
    InputError
        Unless ``method`` is in :data:`GAMMA_METHODS`.
    """
    check_estimator(method, gamma_free=True)


def fit_arrays(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    method: Method = "nuts",
    eta: float | None = None,
    alpha: float | Sequence[float] = 1.0,
    seed: int = 0,
    mask: np.ndarray | None = None,
    modules: Sequence[str] | None = None,
    action_bias: bool = False,
    gamma: FreeGamma | None = None,
    trials: np.ndarray | None = None,
    **options: Any,
) -> FitResult:
    """Fit the module weights of one data set with the chosen estimator.

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values ``F[t, n, a] = Q1^(n)(s_t^(n), a)``.
    actions : array_like of int, shape (T,)
        Observed actions in ``[0, A)``.
    method : {"nuts", "gridwalk", "mle", "paper-ml", "paper-rml"}, default "nuts"
        ``"nuts"``: :func:`~bayes_modirl.inference.nuts.run_nuts`;
        ``"gridwalk"``: :func:`~bayes_modirl.inference.gridwalk.run_gridwalk` (eta fixed);
        ``"mle"``: :func:`~bayes_modirl.inference.mle.fit_mle` (MAP when alpha > 1);
        ``"paper-ml"`` / ``"paper-rml"``: :func:`~bayes_modirl.inference.paper_ml.fit_paper_ml`
        (Eq. 20 / Eq. 24, eta fixed, alpha must be 1).
    eta : float, optional
        Fixed inverse temperature; ``None`` (default) estimates it.
    alpha : float or sequence of float, default 1.0
        Dirichlet concentration of the weights' prior.
    seed : int, default 0
        Seed of the samplers (the optimisers are deterministic).
    mask : array_like of bool, shape (T,), optional
        ``False`` for padding steps.
    modules : sequence of str, optional
        Module names (default: target, obstacle, walkway for three modules).
    action_bias : bool, default False
        Add intrinsic action preferences, one zero-sum bias per action, to the logits
        (``eta * sum_n w_n F[t, n, a] + b_a``; see :mod:`bayes_modirl.inference.model`).
        NUTS (prior scale ``action_bias_scale``, default 1 nat) and MLE only.
    gamma : FreeGamma, optional
        Infer every module's discount factor too, from the module states of every step,
        with the Q-tables as splines in γ (NUTS and MLE;
        :class:`~bayes_modirl.inference.gamma_splines.FreeGamma`: the splines, the states
        (T, N) and the prior's range). ``F`` is then used only for the identifiability
        checks (e.g. at the world's γ).
    trials : array_like of int, shape (T,), optional
        The trial of every step: the fit's held-out quality by trial
        (:func:`~bayes_modirl.inference.heldout.heldout_by_trial`) is then stored in its
        DataTree (root attribute ``heldout``) and summarised as ``fit_quality.heldout``
        (with free γ, each fold refits the γs too).
    **options
        Passed to the estimator (e.g. ``draws``, ``chains``, ``warmup``, Gridwalk's grid
        step ``delta`` (default 0.05; ignored by the other methods), ``proposal``,
        ``factorised``, ``eta_prior``, ``lambda2``, ``collapse``; the samplers' settings
        by :func:`~bayes_modirl.inference.nuts.nuts_arguments` and
        :func:`~bayes_modirl.inference.gridwalk.gridwalk_arguments`).

    Returns
    -------
    FitResult

    Raises
    ------
    InputError
        For bad arrays or arguments, an estimator that needs a fixed eta given none,
        ``alpha`` other than 1 for the paper's maximum-likelihood estimators, or an action
        bias with an estimator that has none (Gridwalk, the paper's estimators).

    Warns
    -----
    IdentifiabilityWarning, SamplerWarning
        When the data cannot identify the weights, or the draws show divergences, R-hat
        above 1.01 or a low ESS (:mod:`~bayes_modirl.inference.identifiability`,
        :mod:`~bayes_modirl.inference.diagnostics`; also in ``diagnostics["warnings"]``).
    """
    start = time.perf_counter()
    if {"gamma_tables", "states", "gamma_range"} & options.keys():
        raise InputError(
            "a free-gamma fit takes gamma=FreeGamma(tables, states, range), not gamma_tables, "
            "states or gamma_range"
        )
    check_estimator(
        method, eta_free=eta is None, action_bias=action_bias, gamma_free=gamma is not None
    )
    if action_bias:
        options["action_bias"] = True
    F, actions, mask = check_data(F, actions, mask)
    modules = check_modules(modules, F.shape[1])
    alpha_vec = check_alpha(alpha, F.shape[1])
    eta = check_eta(eta)
    unidentified = identifiability_problems(F, actions, mask, eta_free=eta is None, modules=modules)
    warn_identifiability(unidentified)

    point = None
    common = {"mask": mask, "factorised": options.pop("factorised", False)}
    delta = options.pop("delta", 0.05)
    given = {"eta": eta, "alpha": alpha_vec, "seed": seed, "modules": modules, **common}
    if method == "nuts":
        data = None if gamma is not None else F
        dt = run_nuts(data, actions, **nuts_arguments(gamma=gamma, **given, **options))
    elif method == "gridwalk":
        dt = run_gridwalk(F, actions, **given, **gridwalk_arguments(delta=delta, **options))
    else:
        point, dt = _point_fit(method, F, actions, eta, alpha_vec, gamma, seed, modules, common,
                               options)  # fmt: skip
    if trials is not None:
        held = heldout_by_trial(
            F, actions, trials, mask=mask, eta=eta, action_bias=action_bias, gamma=gamma,
            eta_prior=options.get("eta_prior"),
            action_bias_scale=options.get("action_bias_scale"),
        )  # fmt: skip
        dt.attrs["heldout"] = json.dumps(held)
    summary = summarize(dt, ci_prob=DEFAULT_CI_PROB, data_problems=unidentified)
    seconds = time.perf_counter() - start
    return FitResult(method, modules, summary, seconds, datatree=dt, point=point)


def _point_fit(
    method: str,
    F: np.ndarray,
    actions: np.ndarray,
    eta: float | None,
    alpha: np.ndarray,
    gamma: FreeGamma | None,
    seed: int,
    modules: tuple[str, ...],
    common: dict[str, Any],
    options: dict[str, Any],
) -> tuple[PointEstimate, Any]:
    """A maximum-likelihood (or MAP) estimate, by ``fit_mle`` or the paper's Eq. 20/24,
    and its DataTree (the features at the estimated γ with a free γ)."""
    if method == "mle":
        point = fit_mle(
            None if gamma is not None else F,
            actions,
            eta=eta,
            alpha=alpha,
            gamma=gamma,
            **common,
            **options,
        )
    else:
        if np.any(alpha != 1.0):
            raise InputError(
                f"{method} is a maximum-likelihood estimator and takes no prior; "
                f"alpha must be 1, got {alpha.tolist()}"
            )
        point = fit_paper_ml(
            F, actions, eta=eta, regularised=method == "paper-rml", **common, **options
        )
    attrs = fit_attrs(
        method,
        modules,
        alpha=alpha,
        eta=eta,
        seed=seed,
        factorised=common["factorised"],
        **(
            {}
            if point.gamma is None
            else free_gamma_attrs(
                gamma.tables, point.details["gamma_low"], point.details["gamma_high"]
            )
        ),
        **options,
    )
    states = None
    if point.gamma is not None:  # the features at the estimated γ, and the states
        states = np.asarray(gamma.states)
        F = gamma.tables.interpolate(point.gamma)[np.arange(F.shape[1])[None], states]
    dt = point_datatree(
        point, F=F, actions=actions, mask=common["mask"], modules=modules, attrs=attrs,
        states=states,
    )  # fmt: skip
    return point, dt
