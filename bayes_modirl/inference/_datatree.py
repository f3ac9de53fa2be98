"""Assemble sampler output into an ArviZ 1.x :class:`xarray.DataTree`.

NUTS and Gridwalk both end here, so their fits have the same groups, variables, dims and
attributes, and every diagnostic or plot works the same on either:

- ``posterior``: ``w`` (chain, draw, module), ``beta`` (chain, draw, module), ``eta``
  (chain, draw) when it was inferred, and ``action_bias`` (chain, draw, action) when the fit
  had intrinsic action preferences;
- ``sample_stats``: whatever the sampler records (``diverging``, ``acceptance_rate``, ``lp``...);
- ``log_likelihood``: ``action`` (chain, draw, step), from :func:`numpyro.infer.log_likelihood`
  on :func:`~bayes_modirl.inference.model.modirl_model`;
- ``posterior_predictive``: ``action`` (chain, draw, step), from
  :class:`numpyro.infer.Predictive` on the same model;
- ``observed_data``: ``action`` (step);
- ``constant_data``: ``F`` (step, module, action) and, when eta was fixed, ``eta``; for a fit
  on collapsed data (:mod:`bayes_modirl.inference.sufficient`), ``F`` (row, module, action)
  holds the distinct rows and ``step_row`` (step) the row of each step;
- root attributes: the fit configuration (see :func:`fit_attrs`).

Point estimates get a smaller tree of the same style (:func:`point_datatree`).

Padding steps (``mask == False``) are dropped: the ``step`` coordinate holds the indices of
the real steps in the input arrays.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Mapping
from functools import partial
from typing import Any

import jax
import numpy as np
import xarray as xr
from arviz_base import from_dict
from numpyro.infer import Predictive
from numpyro.infer import log_likelihood as numpyro_log_likelihood

from bayes_modirl.inference.model import ModelOptions, modirl_model
from bayes_modirl.inference.point import PointEstimate

_VERSIONED = ("bayes_modirl", "jax", "numpyro", "arviz")


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        if package == "bayes_modirl":
            import bayes_modirl

            return bayes_modirl.__version__
        return "unknown"


def _attr_value(value: Any) -> Any:
    """Make ``value`` storable both as JSON and as a NetCDF attribute."""
    if value is None:
        return "none"
    if isinstance(value, bool | np.bool_):
        return int(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray | tuple | list):
        return [_attr_value(v) for v in np.asarray(value).tolist()]
    return value


def fit_attrs(method: str, modules: tuple[str, ...], **config: Any) -> dict[str, Any]:
    """Root attributes describing a fit.

    Parameters
    ----------
    method : str
        Estimator name (``"nuts"``, ``"gridwalk"``, ...).
    modules : tuple of str
        Module names, in order.
    **config
        Settings of the fit (``alpha``, ``eta``, ``seed``, ``draws``...). ``eta=None`` is
        stored as ``"free"``, other ``None`` as ``"none"``, booleans as 0/1 and arrays as
        lists, so that every value is JSON-serialisable and a valid NetCDF attribute.

    Returns
    -------
    dict
        Also holds ``<package>_version`` for bayes_modirl, jax, numpyro and arviz.
    """
    attrs: dict[str, Any] = {"method": method, "modules": list(modules)}
    for key, value in config.items():
        attrs[key] = "free" if key == "eta" and value is None else _attr_value(value)
    for package in _VERSIONED:
        attrs[f"{package}_version"] = _version(package)
    return attrs


@partial(jax.jit, static_argnames=("factorised",))
def _pointwise_and_predictive(
    key: jax.Array,
    samples: Mapping[str, jax.Array],
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    alpha: jax.Array,
    eta: jax.Array | None,
    bias_scale: jax.Array | None,
    gamma_tables: tuple[jax.Array, jax.Array] | None,
    gamma_range: tuple[jax.Array, jax.Array],
    *,
    factorised: bool,
) -> tuple[jax.Array, jax.Array]:
    model = partial(
        modirl_model,
        factorised=factorised,
        bias_scale=bias_scale,
        gamma=None if gamma_tables is None else (*gamma_tables, *gamma_range),
    )
    ll = numpyro_log_likelihood(model, samples, F, actions, mask, alpha, eta, batch_ndims=2)
    predictive = Predictive(
        model, posterior_samples=samples, return_sites=["action"], batch_ndims=2
    )
    return ll["action"], predictive(key, F, None, mask, alpha, eta)["action"]


def build_datatree(
    *,
    posterior: Mapping[str, np.ndarray],
    sample_stats: Mapping[str, np.ndarray],
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    modules: tuple[str, ...],
    model: ModelOptions,
    key: jax.Array,
    attrs: Mapping[str, Any],
    pointwise: bool = True,
    step_row: np.ndarray | None = None,
    gamma: tuple[np.ndarray, np.ndarray, float, float] | None = None,
) -> xr.DataTree:
    """Build the fit's DataTree from posterior draws.

    Parameters
    ----------
    posterior : mapping
        ``w`` of shape (C, D, N), when eta was inferred ``eta`` of shape (C, D), and with an
        action bias the intrinsic action preferences ``action_bias`` (C, D, A).
    sample_stats : mapping
        Sampler statistics of shape (C, D).
    F : numpy.ndarray, shape (T, N, A), or (U, N, A) with ``step_row``
    actions : numpy.ndarray of int, shape (T,)
    mask : numpy.ndarray of bool, shape (T,)
    modules : tuple of str, length N
    model : ModelOptions
        The fit's model, checked: ``alpha`` of shape (N,), the fixed ``eta`` (or ``None``
        when ``posterior`` holds eta draws), the action bias and its prior scale, the
        factorised likelihood or not.
    key : jax.Array
        PRNG key for the posterior-predictive draws.
    attrs : mapping
        Root attributes (from :func:`fit_attrs`).
    pointwise : bool, default True
        Whether to compute and attach the pointwise log-likelihood and the
        posterior-predictive actions.
    step_row : numpy.ndarray of int, shape (T,), optional
        For collapsed data: ``F`` holds distinct rows and step ``t`` has row
        ``F[step_row[t]]`` (``-1`` on masked steps).
    gamma : (numpy.ndarray, numpy.ndarray, float, float), optional
        Knots (G,) and spline coefficients (N, G - 1, 4, S, A) of a free-γ fit, and the
        range of its uniform prior; ``posterior`` then holds ``gamma`` (C, D, N) and ``F``
        state indices (see :func:`~bayes_modirl.inference.model.modirl_model`).

    Returns
    -------
    xarray.DataTree
    """
    eta, factorised = model.eta, model.factorised
    bias_scale = model.action_bias_scale if model.action_bias else None
    gamma_tables = None if gamma is None else gamma[:2]
    gamma_range = (0.5, 0.99) if gamma is None else gamma[2:]
    w = np.asarray(posterior["w"])
    eta_draws = None if eta is not None else np.asarray(posterior["eta"])
    beta = w * (eta if eta is not None else eta_draws[..., None])
    # device_put, not jnp.asarray, which compiles a copy for every new shape
    samples = {"w": jax.device_put(w)}
    if eta is None:
        samples["eta"] = jax.device_put(eta_draws)
    if bias_scale is not None:
        samples["action_bias"] = jax.device_put(posterior["action_bias"])
    if gamma_tables is not None:
        samples["gamma"] = jax.device_put(posterior["gamma"])
    ll = pred = None
    if pointwise:
        F_steps = F if step_row is None else F[np.maximum(step_row, 0)]
        ll, pred = _pointwise_and_predictive(
            key,
            samples,
            jax.device_put(F_steps),
            jax.device_put(actions),
            jax.device_put(mask),
            jax.device_put(model.alpha),
            None if eta is None else jax.device_put(eta),
            None if bias_scale is None else jax.device_put(bias_scale),
            None if gamma_tables is None else tuple(jax.device_put(x) for x in gamma_tables),
            tuple(jax.device_put(b) for b in gamma_range),
            factorised=factorised,
        )

    post = {"w": w, "beta": beta}
    if eta is None:
        post["eta"] = eta_draws
    if bias_scale is not None:
        post["action_bias"] = np.asarray(posterior["action_bias"])
    states = None
    if gamma_tables is not None:
        post["gamma"] = np.asarray(posterior["gamma"])
        from bayes_modirl.inference.gamma_splines import features_at

        states = np.asarray(F)[:, :, 0].astype(np.int64)
        F = features_at(gamma_tables, states, post["gamma"].mean(axis=(0, 1)))
    data = {
        "posterior": post,
        "sample_stats": {k: np.asarray(v) for k, v in sample_stats.items()},
        **_data_groups(F, actions, mask, eta, step_row, states),
    }
    if ll is not None:
        data["log_likelihood"] = {"action": np.asarray(ll)[..., mask]}
    if pred is not None:
        data["posterior_predictive"] = {
            "action": np.asarray(pred)[..., mask].astype(np.min_scalar_type(F.shape[2] - 1))
        }
    dims = (
        _DIMS
        if step_row is None
        else {**_DIMS, "F": ["row", "module", "action"], "states": ["row", "module"]}
    )
    coords = _coords(F, mask, modules)
    if step_row is not None:
        coords["row"] = np.arange(F.shape[0])
    return from_dict(data, coords=coords, dims=dims, attrs={"/": dict(attrs)})


_DIMS = {
    "w": ["module"],
    "beta": ["module"],
    "w_sd": ["module"],
    "action_bias": ["action"],
    "action_bias_sd": ["action"],
    "action": ["step"],
    "F": ["step", "module", "action"],
    "step_row": ["step"],
    "gamma": ["module"],
    "gamma_sd": ["module"],
    "states": ["step", "module"],
}


def _coords(F: np.ndarray, mask: np.ndarray, modules: tuple[str, ...]) -> dict[str, Any]:
    return {
        "module": list(modules),
        "step": np.flatnonzero(mask),
        "action": np.arange(F.shape[2]),
    }


def _data_groups(
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    eta: float | None,
    step_row: np.ndarray | None = None,
    states: np.ndarray | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """``observed_data`` and ``constant_data`` groups of the real (unmasked) steps.

    ``states`` (T, N) or per row (U, N) are the module states of a free-γ fit.
    """
    real = slice(None) if mask.all() else mask  # a view, not a copy, of long recordings
    if step_row is None:
        constant = {"F": np.asarray(F)[real]}
        if states is not None:
            constant["states"] = np.asarray(states)[real]
    else:
        constant = {"F": np.asarray(F), "step_row": np.asarray(step_row)[real]}
        if states is not None:
            constant["states"] = np.asarray(states)
    if eta is not None:
        constant["eta"] = np.asarray(eta)
    return {
        "observed_data": {"action": np.asarray(actions)[real]},
        "constant_data": constant,
    }


def point_datatree(
    estimate: PointEstimate,
    *,
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    modules: tuple[str, ...],
    attrs: Mapping[str, Any],
    states: np.ndarray | None = None,
) -> xr.DataTree:
    """DataTree of a point estimate, so that every fit can be saved the same way.

    Groups: ``point_estimate`` (``w``, ``beta``, ``eta``, ``log_likelihood``, where defined
    ``w_sd`` and ``eta_sd``, for a fit with intrinsic action preferences ``action_bias``
    and ``action_bias_sd`` (action), and for a fit with free γ ``gamma`` and ``gamma_sd``
    (module)), ``observed_data``, ``constant_data`` (with ``states`` when given); the
    configuration and the optimiser's report in the root attributes.

    Parameters
    ----------
    estimate : PointEstimate
    F : numpy.ndarray, shape (T, N, A)
    actions : numpy.ndarray of int, shape (T,)
    mask : numpy.ndarray of bool, shape (T,)
    modules : tuple of str, length N
    attrs : mapping
        Root attributes (from :func:`fit_attrs`).
    states : numpy.ndarray of int, shape (T, N), optional
        Module states of a free-γ fit (``F`` then holds the features at the estimated γ).

    Returns
    -------
    xarray.DataTree
    """
    point = {
        "w": estimate.w,
        "beta": estimate.beta,
        "eta": np.asarray(estimate.eta),
        "log_likelihood": np.asarray(estimate.log_likelihood),
    }
    if estimate.w_sd is not None:
        point["w_sd"] = estimate.w_sd
    if estimate.eta_sd is not None:
        point["eta_sd"] = np.asarray(estimate.eta_sd)
    if estimate.action_bias is not None:
        point["action_bias"] = estimate.action_bias
    if estimate.action_bias_sd is not None:
        point["action_bias_sd"] = estimate.action_bias_sd
    if estimate.gamma is not None:
        point["gamma"] = estimate.gamma
    if estimate.gamma_sd is not None:
        point["gamma_sd"] = estimate.gamma_sd
    data = {
        "point_estimate": point,
        **_data_groups(F, actions, mask, None if estimate.eta_free else estimate.eta, None, states),
    }
    report = {
        "converged": int(estimate.converged),
        "message": estimate.message,
        "iterations": estimate.iterations,
        "objective": estimate.objective,
        **({} if estimate.multiplier is None else {"multiplier": estimate.multiplier}),
        **{k: float(v) for k, v in estimate.details.items()},
    }
    return from_dict(
        data,
        coords=_coords(F, mask, modules),
        dims=_DIMS,
        sample_dims=[],
        attrs={"/": {**dict(attrs), **report}},
    )
