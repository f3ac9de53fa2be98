"""Synthetic data for the inference tests, made with NumPy only (independent of the package).

The features imitate unit Q-values of the default world: each module prefers the heading
change that points at its nearest object, its values over the five heading changes are a
smooth bump around that preference on top of a state value that is the same for every action
(and so cancels in the softmax), and the modules differ in how much their values vary across
actions (the obstacle module least).
"""

from __future__ import annotations

import numpy as np

SPREADS = (0.4, 0.2, 0.45)
"""Action spread of the target, obstacle and walkway modules' unit Q-values."""

NUTS_OPTIONS = {"draws": 1000, "warmup": 300, "chains": 4}
"""Sampler settings shared by the NUTS tests, so that they share compilations."""


def unit_q_features(
    rng: np.random.Generator,
    n_steps: int,
    spreads=SPREADS,
    n_actions: int = 5,
    ahead_sd: dict[int, float] | None = None,
) -> np.ndarray:
    """Unit-Q-like features, shape (T, N, A), N = len(spreads).

    Each module's preferred heading change is uniform over ±60°, except for the modules in
    ``ahead_sd`` (module index → sd in degrees), whose preference is normal around straight
    ahead: a walkway module of a walker who mostly follows the path.
    """
    spreads = np.asarray(spreads, dtype=float)
    headings = np.deg2rad(np.linspace(-30.0, 30.0, n_actions))
    preferred = rng.uniform(-np.pi / 3, np.pi / 3, size=(n_steps, spreads.size))
    for n, sd in (ahead_sd or {}).items():
        preferred[:, n] = np.deg2rad(sd) * rng.standard_normal(n_steps)
    state_value = rng.uniform(0.5, 5.0, size=(n_steps, spreads.size))
    bump = np.exp(-0.5 * ((headings - preferred[..., None]) / np.deg2rad(30.0)) ** 2)
    noise = 0.02 * rng.standard_normal(bump.shape)
    return state_value[..., None] + spreads[:, None] * (bump + noise)


def softmax_actions(
    rng: np.random.Generator, F: np.ndarray, w: np.ndarray, eta: float, bias=None
) -> np.ndarray:
    """Actions drawn from the joint softmax of ``eta * sum_n w_n F[t, n, :] + bias``, shape (T,)."""
    logits = eta * np.einsum("tna,n->ta", F, np.asarray(w, dtype=float))
    if bias is not None:
        logits = logits + np.asarray(bias, dtype=float)
    p = np.exp(logits - logits.max(axis=1, keepdims=True))
    p /= p.sum(axis=1, keepdims=True)
    u = rng.random(len(F))
    return np.minimum((u[:, None] > np.cumsum(p, axis=1)).sum(axis=1), F.shape[2] - 1)


def dataset(seed: int, n_steps: int, w, eta: float) -> tuple[np.ndarray, np.ndarray]:
    """Features and actions for true weights ``w`` and inverse temperature ``eta``."""
    rng = np.random.default_rng(seed)
    F = unit_q_features(rng, n_steps, SPREADS if len(w) == 3 else (0.3,) * len(w))
    return F, softmax_actions(rng, F, np.asarray(w), eta)


def padded(F: np.ndarray, actions: np.ndarray, length: int):
    """Pad features and actions to ``length`` steps; returns ``(F, actions, mask)``."""
    extra = length - len(actions)
    F_pad = np.concatenate([F, np.zeros((extra, *F.shape[1:]))])
    actions_pad = np.concatenate([actions, np.zeros(extra, dtype=actions.dtype)])
    return F_pad, actions_pad, np.arange(length) < len(actions)
