"""Module MDPs estimated from the world's own geometry, and two solvers for unit Q-tables.

Each module sees one object (or the walkway) in egocentric coordinates. Its transition model
``T[a, s, s']`` is estimated by Monte Carlo: continuous configurations are sampled uniformly
(by area for objects, by length × angle for the walkway) inside every state's bin, the
walker takes each action with :func:`~bayes_modirl.world.geometry.advance` — the same
function the simulated walker uses — and the result is encoded with the same encoders.
The world and the module models therefore share one set of sign conventions.

Unit rewards (reward 1, paper Eq. 12):

* ``target``: entering contact; the target then disappears, so contact states are terminal.
* ``obstacle``: every step that does not end in contact.
* ``walkway``: every step that ends on the walkway (``|ρ| ≤ width / 2``).

Solvers: :func:`value_iteration` on the estimated model (paper Eq. 2), and
:func:`q_learning` (paper Eqs. 3–4) from sampled experience of the continuous kinematics,
which never sees the estimated transition matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import (
    encode_object,
    encode_walkway,
    heading_edges,
    object_distance_edges,
    split_state,
    walkway_distance_edges,
)
from bayes_modirl.world.geometry import Walkway, advance, relative_polar

_LINE = Walkway(np.array([[-1e4, 0.0], [1e4, 0.0]]), 1.0)  # an endless straight centre line


@dataclass(frozen=True)
class ModuleMDP:
    """A module's MDP with unit reward.

    Attributes
    ----------
    name
        Module name.
    transitions
        ``T[a, s, s']``, shape (A, S, S); rows of terminal states are all zero.
    rewards
        Expected unit reward ``R[s, a]`` of the transition, shape (S, A).
    terminal
        Terminal states, shape (S,) bool (target contact; none for the other modules).
    gamma
        Discount factor.
    """

    name: str
    transitions: np.ndarray
    rewards: np.ndarray
    terminal: np.ndarray
    gamma: float


def terminal_states(module: str, cfg: WorldConfig) -> np.ndarray:
    """Terminal states of a module, shape (S,) bool: the target's contact states."""
    dist, _ = split_state(np.arange(cfg.n_states), cfg)
    return (dist == 0) if module == "target" else np.zeros(cfg.n_states, bool)


def sample_in_states(
    module: str, states: np.ndarray, cfg: WorldConfig, rng: np.random.Generator
) -> np.ndarray:
    """Continuous egocentric configurations drawn uniformly inside the given states' bins.

    Parameters
    ----------
    module
        Module name.
    states
        State indices, any shape.
    cfg
        World configuration.
    rng
        Random generator.

    Returns
    -------
    numpy.ndarray
        Shape ``states.shape + (2,)``: (distance, bearing) for object modules, (ρ, ψ) for
        the walkway.
    """
    dist_bin, head_bin = split_state(np.asarray(states), cfg)
    h = heading_edges(cfg)[head_bin]
    angle = rng.uniform(h[..., 0], h[..., 1])
    u = rng.uniform(size=np.shape(dist_bin))
    if module == "walkway":
        e = walkway_distance_edges(cfg)[dist_bin]
        radial = e[..., 0] + u * (e[..., 1] - e[..., 0])
    else:
        e = object_distance_edges(cfg)[dist_bin]
        radial = np.sqrt(e[..., 0] ** 2 + u * (e[..., 1] ** 2 - e[..., 0] ** 2))
    return np.stack([radial, angle], axis=-1)


def step_module(
    module: str, cont: np.ndarray, action: np.ndarray, cfg: WorldConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move the walker by one action in a module's egocentric frame.

    Parameters
    ----------
    module
        Module name.
    cont
        Continuous configurations, shape (..., 2) as returned by :func:`sample_in_states`.
    action
        Action indices, shape broadcastable to (...).
    cfg
        World configuration.

    Returns
    -------
    next_cont : numpy.ndarray
        Shape (..., 2).
    next_state : numpy.ndarray
        Shape (...), state indices after the step.
    reward : numpy.ndarray
        Shape (...), the unit reward of the transition.
    """
    turn = cfg.turns_rad[np.asarray(action)]
    radial, angle = cont[..., 0], cont[..., 1]
    if module == "walkway":
        # Walker at (0, ρ) beside the line y = 0 running along +x, heading −ψ.
        xy = np.stack([np.zeros_like(radial), radial], axis=-1)
        xy1, h1 = advance(xy, -angle, turn, cfg.step_length)
        rho1, direction = _LINE.locate(xy1)
        psi1 = direction - h1
        s1 = encode_walkway(rho1, psi1, cfg)
        reward = (np.abs(rho1) <= cfg.walkway_width / 2).astype(float)
        nxt = np.stack([rho1, (psi1 + np.pi) % (2 * np.pi) - np.pi], axis=-1)
    else:
        # Walker at the origin heading along +x, the object at (d cos θ, d sin θ).
        obj = np.stack([radial * np.cos(angle), radial * np.sin(angle)], axis=-1)
        xy1, h1 = advance(np.zeros_like(obj), np.zeros_like(radial), turn, cfg.step_length)
        d1, b1 = relative_polar(xy1, h1, obj)
        s1 = encode_object(d1, b1, cfg)
        contact = d1 < cfg.contact_radius
        reward = (contact if module == "target" else ~contact).astype(float)
        nxt = np.stack([d1, b1], axis=-1)
    return nxt, s1, reward


def estimate_mdp(module: str, cfg: WorldConfig, rng: np.random.Generator) -> ModuleMDP:
    """Estimate a module's transition model and unit rewards by Monte Carlo.

    ``cfg.mc_samples`` configurations are drawn inside each state and moved by each action.

    Returns
    -------
    ModuleMDP
        With ``transitions`` (A, S, S) and ``rewards`` (S, A).
    """
    S, A, M = cfg.n_states, cfg.n_actions, cfg.mc_samples
    states = np.repeat(np.arange(S), M)  # (S*M,)
    cont = sample_in_states(module, states, cfg, rng)
    term = terminal_states(module, cfg)
    T = np.zeros((A, S, S))
    R = np.zeros((S, A))
    for a in range(A):
        _, s1, r = step_module(module, cont, np.full(states.shape, a), cfg)
        np.add.at(T[a], (states, s1), 1.0 / M)
        R[:, a] = r.reshape(S, M).mean(axis=1)
    T[:, term, :] = 0.0
    R[term, :] = 0.0
    gamma = cfg.gamma[cfg.modules.index(module)]
    return ModuleMDP(module, T, R, term, gamma)


def observed_transition_probability(
    transitions: np.ndarray, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray
) -> np.ndarray:
    """Probability of observed transitions under a module's transition model.

    The check that the world and the module models agree: transitions recorded while a
    walker moves in the world should be likely under ``T`` (a mirrored sign convention makes
    many of them impossible).

    Parameters
    ----------
    transitions
        ``T[a, s, s']`` of one module, shape (A, S, S).
    states, actions, next_states
        Observed ``s_t``, ``a_t``, ``s_{t+1}``, each of the same shape (...).

    Returns
    -------
    numpy.ndarray
        ``T[a_t, s_t, s_{t+1}]``, shape (...).
    """
    return transitions[np.asarray(actions), np.asarray(states), np.asarray(next_states)]


def value_iteration(mdp: ModuleMDP, tol: float = 1e-10, max_iter: int = 100_000) -> np.ndarray:
    """Optimal Q by value iteration (Bellman optimality, paper Eq. 2).

    Parameters
    ----------
    mdp
        The module MDP.
    tol
        Stop when the largest change of Q is below this.
    max_iter
        Iteration limit.

    Returns
    -------
    numpy.ndarray
        ``Q[s, a]``, shape (S, A); zero in terminal states.
    """
    S, A = mdp.rewards.shape
    Q = np.zeros((S, A))
    for _ in range(max_iter):
        V = np.where(mdp.terminal, 0.0, Q.max(axis=1))
        Q_new = mdp.rewards + mdp.gamma * np.einsum("asn,n->sa", mdp.transitions, V)
        if np.max(np.abs(Q_new - Q)) < tol:
            return Q_new
        Q = Q_new
    raise RuntimeError(f"value iteration did not converge in {max_iter} iterations")


def q_learning(
    module: str,
    cfg: WorldConfig,
    *,
    rule: Literal["q-learning", "sarsa"] = "q-learning",
    n_iterations: int = 3000,
    batch_size: int = 4096,
    seed: int = 0,
) -> np.ndarray:
    """Unit Q-table learned from sampled experience with temporal differences (Eqs. 3–4).

    Each iteration draws a batch of states uniformly, a continuous configuration inside each,
    and a uniformly random (exploring) action; the walker moves with the continuous module
    kinematics (:func:`step_module`), and every visited ``(s, a)`` moves towards its TD
    target with a learning rate ``α = n(s, a)^{-0.6}``. ``rule="q-learning"`` bootstraps
    with ``max_a' Q(s', a')``; ``rule="sarsa"`` with ``Q(s', a')`` for an ε-greedy ``a'``
    whose ε decays as ``1/√k`` (so both converge to the optimal Q).

    Returns
    -------
    numpy.ndarray
        ``Q[s, a]``, shape (S, A).
    """
    rng = np.random.default_rng(seed)
    S, A = cfg.n_states, cfg.n_actions
    gamma = cfg.gamma[cfg.modules.index(module)]
    term = terminal_states(module, cfg)
    Q = np.zeros((S, A))
    visits = np.zeros(S * A)
    live = np.flatnonzero(~term)
    for k in range(1, n_iterations + 1):
        s = rng.choice(live, size=batch_size)
        a = rng.integers(A, size=batch_size)
        cont = sample_in_states(module, s, cfg, rng)
        _, s1, r = step_module(module, cont, a, cfg)
        if rule == "q-learning":
            boot = Q[s1].max(axis=1)
        else:
            eps = 1.0 / np.sqrt(k)
            greedy = Q[s1].argmax(axis=1)
            a1 = np.where(
                rng.uniform(size=batch_size) < eps, rng.integers(A, size=batch_size), greedy
            )
            boot = Q[s1, a1]
        target = r + gamma * np.where(term[s1], 0.0, boot)
        sa = s * A + a
        count = np.bincount(sa, minlength=S * A)
        total = np.bincount(sa, weights=target, minlength=S * A)
        seen = count > 0
        visits[seen] += count[seen]
        lr = np.zeros(S * A)
        lr[seen] = np.minimum(1.0, count[seen] / visits[seen] ** 0.6)
        q = Q.reshape(-1)
        q[seen] += lr[seen] * (total[seen] / count[seen] - q[seen])
    return Q
