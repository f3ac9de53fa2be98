"""Checks on the arrays that enter the inference layer.

Every public entry point of :mod:`bayes_modirl.inference` passes its data through
:func:`check_data` once, so that a wrong shape or an out-of-range action gives one clear
:class:`~bayes_modirl.errors.InputError` naming the argument instead of a failure deep
inside a compiled sampler.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bayes_modirl.errors import InputError

DEFAULT_MODULES: tuple[str, ...] = ("target", "obstacle", "walkway")
"""Module names used when a feature tensor has the default three modules."""


def check_data(
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate and normalise the feature tensor, the actions and the mask.

    Parameters
    ----------
    F : array_like, shape (T, N, A)
        Unit Q-values, ``F[t, n, a] = Q1^(n)(s_t^(n), a)``. Must be finite.
    actions : array_like of int, shape (T,)
        Observed action indices in ``[0, A)``.
    mask : array_like of bool, shape (T,), optional
        ``True`` for real steps, ``False`` for padding. Default: all steps are real.

    Returns
    -------
    F : numpy.ndarray of float, shape (T, N, A)
    actions : numpy.ndarray of int32, shape (T,)
        Padded steps may hold any integer; they are replaced by 0.
    mask : numpy.ndarray of bool, shape (T,)

    Raises
    ------
    InputError
        If a shape, a dtype or a value is not what is expected.
    """
    F = np.asarray(F)
    if F.ndim != 3:
        raise InputError(f"F must have shape (T, N, A), got an array of shape {F.shape}")
    if not np.issubdtype(F.dtype, np.floating) and not np.issubdtype(F.dtype, np.integer):
        raise InputError(f"F must be numeric, got dtype {F.dtype}")
    T, N, A = F.shape
    if T == 0 or N == 0 or A < 2:
        raise InputError(f"F needs T >= 1 steps, N >= 1 modules and A >= 2 actions, got {F.shape}")
    if not np.issubdtype(F.dtype, np.floating):
        F = F.astype(np.float64)
    if not np.all(np.isfinite(F)):
        raise InputError("F contains non-finite values (NaN or infinity)")

    actions = np.asarray(actions)
    if actions.shape != (T,):
        raise InputError(f"actions must have shape ({T},) to match F, got {actions.shape}")
    if not np.issubdtype(actions.dtype, np.integer):
        as_int = np.rint(actions) if np.issubdtype(actions.dtype, np.floating) else None
        if as_int is None or not np.array_equal(as_int, actions):
            raise InputError(f"actions must be integers, got dtype {actions.dtype}")
        actions = as_int

    if mask is None:
        mask = np.ones(T, dtype=bool)
    else:
        mask = np.asarray(mask)
        if mask.shape != (T,):
            raise InputError(f"mask must have shape ({T},) to match F, got {mask.shape}")
        if mask.dtype != bool:
            raise InputError(f"mask must be boolean, got dtype {mask.dtype}")
        if not mask.any():
            raise InputError("mask excludes every step; there is nothing to fit")

    real = actions[mask]
    if real.size and (real.min() < 0 or real.max() >= A):
        bad = int(real[(real < 0) | (real >= A)][0])
        raise InputError(f"actions must lie in [0, {A}) for A = {A} actions, found {bad}")
    actions = np.where(mask, actions, 0).astype(np.int32)
    return F, actions, mask


def check_modules(modules: Sequence[str] | None, n_modules: int) -> tuple[str, ...]:
    """Return module labels for ``n_modules`` modules.

    Parameters
    ----------
    modules : sequence of str, optional
        One distinct name per module, in the order of ``F``'s second axis. Default:
        :data:`DEFAULT_MODULES` when there are three modules, else ``module_0``, ...
    n_modules : int
        Number of modules N.

    Returns
    -------
    tuple of str, length N
    """
    if modules is None:
        if n_modules == len(DEFAULT_MODULES):
            return DEFAULT_MODULES
        return tuple(f"module_{i}" for i in range(n_modules))
    modules = tuple(modules)
    if len(modules) != n_modules or not all(isinstance(m, str) for m in modules):
        raise InputError(f"modules must be {n_modules} strings, one per module, got {modules!r}")
    if len(set(modules)) != n_modules:
        raise InputError(f"module names must be distinct, got {modules!r}")
    return modules


def check_alpha(alpha: float | Sequence[float] | np.ndarray, n_modules: int) -> np.ndarray:
    """Broadcast a Dirichlet concentration to one positive value per module.

    Parameters
    ----------
    alpha : float or array_like, shape (N,)
        Concentration; a scalar applies to every module.
    n_modules : int
        Number of modules N.

    Returns
    -------
    numpy.ndarray of float64, shape (N,)
    """
    arr = np.asarray(alpha, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n_modules, float(arr))
    if arr.shape != (n_modules,):
        raise InputError(f"alpha must be a number or {n_modules} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise InputError(f"alpha must be positive, got {arr.tolist()}")
    return arr


def check_eta(eta: float | None) -> float | None:
    """Return a fixed inverse temperature as a float, or ``None`` when it is free.

    Parameters
    ----------
    eta : float or None
        A positive finite number, or ``None`` for an inferred eta.
    """
    if eta is None:
        return None
    eta = float(eta)
    if not np.isfinite(eta) or eta <= 0:
        raise InputError(f"eta must be a positive number or None (free), got {eta}")
    return eta


def check_action_bias(action_bias: bool, scale: float, factorised: bool = False) -> float | None:
    """The prior scale of intrinsic action preferences, or ``None`` when they are off.

    Parameters
    ----------
    action_bias : bool
        Whether the logits get a per-action bias.
    scale : float
        Prior scale (nats) of the bias; a positive finite number.
    factorised : bool, default False
        Whether the paper's factorised likelihood is used, which takes no bias.
    """
    if not action_bias:
        return None
    if factorised:
        raise InputError(
            "the action bias belongs to the joint softmax; the paper's factorised "
            "likelihood (factorised=True) takes none"
        )
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"action_bias_scale must be a positive number, got {scale}")
    return scale
