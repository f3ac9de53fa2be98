"""Model comparison between module sets by PSIS-LOO, leaving out whole trials.

Steps within a trial are strongly dependent (each depends on where the previous ones led), so
the unit of prediction is the trial: the pointwise log-likelihood is summed per trial before
ArviZ's PSIS-LOO, which then estimates how well each model predicts a left-out trial.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.io import state_columns
from bayes_modirl.world.qtables import QTables


def log_likelihood_by_trial(dt: xr.DataTree, trial: Sequence[str]) -> xr.DataTree:
    """A fit's DataTree with its per-step log-likelihood summed per trial.

    Parameters
    ----------
    dt
        A single-subject or pooled fit with ``log_likelihood/action`` (chain, draw, step).
    trial
        Trial label of every step, in step order (length T).

    Returns
    -------
    xarray.DataTree
        ``posterior`` and ``log_likelihood/action`` (chain, draw, trial): the log-likelihood
        of each trial's actions.
    """
    ll = dt["log_likelihood"].dataset["action"]
    labels = np.asarray(trial)[ll["step"].values]
    uniq = list(dict.fromkeys(labels))
    summed = np.stack(
        [ll.values[..., labels == u].sum(axis=-1) for u in uniq], axis=-1
    )  # (C, D, K)
    ds = xr.Dataset({"action": (("chain", "draw", "trial"), summed)}, coords={"trial": uniq})
    return xr.DataTree.from_dict(
        {"posterior": dt["posterior"].dataset, "log_likelihood": ds}, name=dt.name
    )


def compare_module_sets(
    steps: pd.DataFrame,
    qtables: QTables,
    module_sets: Mapping[str, Sequence[str]],
    *,
    eta: float | None = None,
    seed: int = 0,
    **options: Any,
) -> tuple[pd.DataFrame, dict[str, xr.DataTree]]:
    """Fit the same steps with different sets of modules and compare them by LOO.

    Parameters
    ----------
    steps
        Validated steps (all rows are pooled into one fit per module set).
    qtables
        Unit Q-tables of all modules.
    module_sets
        Name → modules to use, e.g. ``{"all": [...], "no walkway": ["target", "obstacle"]}``.
    eta
        Fixed η, or ``None`` to infer it.
    seed
        Seed of NUTS.
    **options
        NUTS settings (``draws``, ``warmup``, ``chains``).

    Returns
    -------
    table : pandas.DataFrame
        :func:`arviz_stats.compare`'s table (``elpd``, ``elpd_diff``, ``dse``, ``weight``,
        ...), best model first, indexed by name.
    fits : dict
        The per-trial DataTrees that were compared.
    """
    from bayes_modirl.inference import fit_arrays

    s = steps[state_columns(qtables.modules)].to_numpy()
    F = qtables.features(s)
    actions = steps["action"].to_numpy()

    def fit_set(name: str, mods: Sequence[str]) -> xr.DataTree:
        unknown = [m for m in mods if m not in qtables.modules]
        if unknown or not mods:
            raise InputError(f"module set {name!r}: unknown or empty modules {unknown or mods}")
        idx = [qtables.modules.index(m) for m in mods]
        res = fit_arrays(
            F[:, idx], actions, method="nuts", eta=eta, modules=tuple(mods), seed=seed, **options
        )
        return res.datatree

    return _compare_by_trial(steps, module_sets, fit_set)


def compare_gamma(
    steps: pd.DataFrame,
    qtables: QTables,
    gammas: Mapping[str, Any] | None = None,
    *,
    eta: float | None = None,
    seed: int = 0,
    **options: Any,
) -> tuple[pd.DataFrame, dict[str, xr.DataTree]]:
    """Fit the same steps with fixed and free discount factors and compare them by LOO.

    Leaves out whole trials, like :func:`compare_module_sets`.

    Parameters
    ----------
    steps
        Validated steps (all rows are pooled into one fit per model).
    qtables
        Unit Q-tables of a world (their γ are the world's).
    gammas
        Name → discount factors in :func:`~bayes_modirl.workflow.fit.parse_gamma`'s forms
        (``None``: the world's; ``"free"``; numbers, e.g. ``(0.9, 0.9, 0.9)`` or
        ``{"walkway": 0.8}``). Default ``{"world gamma": None, "free gamma": "free"}``.
    eta, seed
        As for :func:`compare_module_sets`.
    **options
        NUTS settings (``draws``, ``warmup``, ``chains``, ``action_bias``).

    Returns
    -------
    table : pandas.DataFrame
        As for :func:`compare_module_sets`.
    fits : dict
        The per-trial DataTrees that were compared (with ``posterior`` ``gamma`` for a
        free γ).
    """
    from bayes_modirl.inference import fit_arrays
    from bayes_modirl.inference.gamma_splines import FreeGamma
    from bayes_modirl.workflow.fit import parse_gamma, with_gamma

    gammas = {"world gamma": None, "free gamma": "free"} if gammas is None else gammas
    states = steps[state_columns(qtables.modules)].to_numpy()
    actions = steps["action"].to_numpy()

    def fit_gamma(name: str, spec: Any) -> xr.DataTree:
        tables, splines = with_gamma(qtables, parse_gamma(spec, qtables.modules))
        extra = {} if splines is None else {"gamma": FreeGamma(splines, states)}
        res = fit_arrays(
            tables.features(states),
            actions,
            method="nuts",
            eta=eta,
            modules=qtables.modules,
            seed=seed,
            **extra,
            **options,
        )
        return res.datatree

    return _compare_by_trial(steps, gammas, fit_gamma)


def _compare_by_trial(
    steps: pd.DataFrame,
    models: Mapping[str, Any],
    fit_model: Callable[[str, Any], xr.DataTree],
) -> tuple[pd.DataFrame, dict[str, xr.DataTree]]:
    """Fit every model of ``models`` (name → what ``fit_model(name, model)`` fits to
    ``steps``, returning the fit's DataTree) and compare them by PSIS-LOO over whole trials.

    Returns what :func:`compare_module_sets` returns.

    Raises
    ------
    InputError
        If ``steps`` hold fewer than two trials (before any fit).
    """
    from arviz_stats import compare

    trial = (steps["subject"].astype(str) + ":" + steps["trial"].astype(str)).to_numpy()
    if len(set(trial)) < 2:
        raise InputError("leave-one-trial-out comparison needs at least two trials")
    fits = {
        name: log_likelihood_by_trial(fit_model(name, model), trial)
        for name, model in models.items()
    }
    return compare(fits), fits
