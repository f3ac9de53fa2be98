"""Module MDPs estimated from the world's own geometry, and two solvers for unit Q-tables.

Each module (:mod:`~bayes_modirl.world.modules`) sees its part of the world in egocentric
coordinates. Its transition model ``T[a, s, s']`` is estimated by Monte Carlo: continuous
configurations are sampled uniformly inside every state's bin (:meth:`Module.sample`), the
walker takes each action (:meth:`Module.step`, which moves with
:func:`~bayes_modirl.world.geometry.advance` — the same function the simulated walker uses)
and the result is encoded with the same encoders. The world and the module models therefore
share one set of sign conventions. Nothing here names a module: the builder and the solvers
loop over whatever modules a configuration holds.

Unit rewards (reward 1, paper Eq. 12) of the default world's module types:

* collect (``target``): entering contact; the object then vanishes, so contact states are
  terminal.
* avoid (``obstacle``): every step that does not end in contact.
* stay-on (``walkway``): every step that ends on the walkway (``|ρ| ≤ width / 2``).

Solvers: :func:`value_iteration` on the estimated model (paper Eq. 2), and
:func:`q_learning` (paper Eqs. 3–4) from sampled experience of the continuous kinematics,
which never sees the estimated transition matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.modules import Module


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
        Terminal states, shape (S,) bool (e.g. a collected object's contact states).
    gamma
        Discount factor.
    """

    name: str
    transitions: np.ndarray
    rewards: np.ndarray
    terminal: np.ndarray
    gamma: float


def _module(module: Module | str, cfg: WorldConfig) -> Module:
    return module if isinstance(module, Module) else cfg.module(module)


def terminal_states(module: Module | str, cfg: WorldConfig) -> np.ndarray:
    """Terminal states of a module (an object or a name in ``cfg``), shape (S,) bool."""
    return _module(module, cfg).terminal(cfg)


def sample_in_states(
    module: Module | str, states: np.ndarray, cfg: WorldConfig, rng: np.random.Generator
) -> np.ndarray:
    """Continuous egocentric configurations drawn uniformly inside the given states' bins:
    :meth:`Module.sample` of ``module`` (the object, or its name in ``cfg``), whose
    docstring gives the other parameters.

    Returns
    -------
    numpy.ndarray
        Shape ``states.shape + (D,)`` (states of any shape): (distance, bearing) for object
        modules, (ρ, ψ) for the walkway.
    """
    return _module(module, cfg).sample(np.asarray(states), cfg, rng)


def step_module(
    module: Module | str, cont: np.ndarray, action: np.ndarray, cfg: WorldConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move the walker by one action in a module's egocentric frame.

    :meth:`Module.step` of ``module`` (the object, or its name in ``cfg``), whose docstring
    gives the other parameters and the result ``(next_cont, next_state, reward)``.
    """
    return _module(module, cfg).step(cont, action, cfg)


def estimate_mdp(module: Module | str, cfg: WorldConfig, rng: np.random.Generator) -> ModuleMDP:
    """Estimate a module's transition model and unit rewards by Monte Carlo.

    ``cfg.mc_samples`` configurations are drawn inside each state and moved by each action.

    Returns
    -------
    ModuleMDP
        With ``transitions`` (A, S, S) and ``rewards`` (S, A).
    """
    module = _module(module, cfg)
    S, A, M = module.n_states(cfg), cfg.n_actions, cfg.mc_samples
    states = np.repeat(np.arange(S), M)  # (S*M,)
    cont = module.sample(states, cfg, rng)
    term = module.terminal(cfg)
    T = np.zeros((A, S, S))
    R = np.zeros((S, A))
    for a in range(A):
        _, s1, r = module.step(cont, np.full(states.shape, a), cfg)
        np.add.at(T[a], (states, s1), 1.0 / M)
        R[:, a] = r.reshape(S, M).mean(axis=1)
    T[:, term, :] = 0.0
    R[term, :] = 0.0
    return ModuleMDP(module.name, T, R, term, float(module.gamma))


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
    module: Module | str,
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
    module = _module(module, cfg)
    S, A = module.n_states(cfg), cfg.n_actions
    gamma = float(module.gamma)
    term = module.terminal(cfg)
    Q = np.zeros((S, A))
    visits = np.zeros(S * A)
    live = np.flatnonzero(~term)
    for k in range(1, n_iterations + 1):
        s = rng.choice(live, size=batch_size)
        a = rng.integers(A, size=batch_size)
        cont = module.sample(s, cfg, rng)
        _, s1, r = module.step(cont, a, cfg)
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
