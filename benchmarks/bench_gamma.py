"""Cost and accuracy of free discount factors: spline error, gradient cost, fit cost.

Printed, all measured in this one run on this machine:

1. the largest error of the γ splines (:func:`bayes_modirl.gamma_qtables`) against exact
   value iteration at off-grid γ (the midpoints between knots and 100 more points), as a
   fraction of each module's value range;
2. the cost of one log-density gradient of the NumPyro model at T = 1,200 steps with γ
   fixed, with γ free through the splines, and with γ free through differentiating 460
   sweeps of value iteration (enough for γ = 0.99 to converge to 1 %), and their ratios;
3. a warm NUTS fit (default settings: 4 chains, 500 warm-up, 1,000 draws, η fixed; all
   groups) of the same 1,200 simulated steps with γ fixed and with γ free, and the ratio.

Run: ``python -m benchmarks.bench_gamma``.
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.infer.util import initialize_model

import bayes_modirl as bm
from bayes_modirl.inference import FreeGamma, fit_arrays
from bayes_modirl.inference.likelihood import counts_log_likelihood
from bayes_modirl.inference.model import modirl_model
from bayes_modirl.inference.nuts import state_codes
from bayes_modirl.inference.sufficient import one_hot_counts, rows_last
from bayes_modirl.world.mdp import value_iteration
from bayes_modirl.world.qtables import module_mdps

GAMMA = (0.6, 0.95, 0.8)


def spline_error(tables: bm.GammaQTables) -> np.ndarray:
    """Largest off-grid error of each module's spline / its value range, shape (N,)."""
    mdps = module_mdps(tables.config)
    knots = tables.gammas
    test = np.concatenate([(knots[:-1] + knots[1:]) / 2, np.linspace(0.5, 0.99, 102)[1:-1]])
    worst = np.zeros(len(mdps))
    for g in test:
        q = tables.interpolate(g)
        for n, mdp in enumerate(mdps):
            exact = value_iteration(dataclasses.replace(mdp, gamma=float(g)))
            err = np.abs(q[n, : exact.shape[0]] - exact).max() / np.ptp(exact)
            worst[n] = max(worst[n], err)
    return worst


def _gradient_seconds(model, args, repeats: int = 300) -> float:
    info = initialize_model(jax.random.key(0), model, model_args=args)
    grad = jax.jit(jax.grad(info.potential_fn))
    z = info.param_info.z
    jax.block_until_ready(grad(z))
    start = time.perf_counter()
    for _ in range(repeats):
        out = grad(z)
    jax.block_until_ready(out)
    return (time.perf_counter() - start) / repeats


def _value_iteration_model(codes, counts, mdps, sweeps: int) -> None:
    """γ free by differentiating ``sweeps`` Bellman sweeps (the alternative to splines)."""
    P = jnp.asarray(np.stack([m.transitions for m in mdps]), jnp.float32)
    R = jnp.asarray(np.stack([m.rewards for m in mdps]), jnp.float32)
    terminal = jnp.asarray(np.stack([m.terminal for m in mdps]))
    N = len(mdps)
    w = numpyro.sample("w", dist.Dirichlet(jnp.ones(N)))
    gamma = numpyro.sample("gamma", dist.Uniform(0.5 * jnp.ones(N), 0.99).to_event(1))

    def sweep(_, Q):
        V = jnp.where(terminal, 0.0, Q.max(-1))
        return R + gamma[:, None, None] * jnp.einsum("nasm,nm->nsa", P, V)

    Q = jax.lax.fori_loop(0, sweeps, sweep, jnp.zeros_like(R))
    states = codes[:, 0, :].astype(jnp.int32)
    F = jnp.swapaxes(Q[jnp.arange(N)[:, None], states], 1, 2)
    numpyro.factor("ll", counts_log_likelihood(F, counts, w, 30.0))


def gradient_costs(tables: bm.GammaQTables, states: np.ndarray, actions: np.ndarray) -> dict:
    """Seconds per log-density gradient: fixed γ, spline γ, value-iteration γ."""
    qt = bm.load_qtables(tables.config.with_gamma(GAMMA))
    counts = one_hot_counts(actions, np.ones(len(actions), bool), qt.n_actions)
    F, c = rows_last(qt.features(states), counts)
    codes, _ = rows_last(state_codes(tables, states), counts)
    f32 = partial(jnp.asarray, dtype=jnp.float32)
    base = (None, None, 1.0, 30.0, (0.0, 1.0), f32(c))
    splines = tuple(f32(x) for x in tables.spline_arrays())
    return {
        "fixed": _gradient_seconds(modirl_model, (f32(F), *base)),
        "spline": _gradient_seconds(
            partial(modirl_model, gamma=(*splines, 0.5, 0.99)), (f32(codes), *base)
        ),
        "value iteration": _gradient_seconds(
            partial(_value_iteration_model, mdps=module_mdps(tables.config), sweeps=460),
            (f32(codes), f32(c)),
            repeats=5,
        ),
    }


def fit_costs(tables: bm.GammaQTables, states: np.ndarray, actions: np.ndarray) -> dict:
    """Warm NUTS fit seconds with γ fixed (at the truth) and free, same data."""
    qt = bm.load_qtables(tables.config.with_gamma(GAMMA))
    F = qt.features(states)
    out = {}
    for name, extra in (("fixed", {}), ("free", {"gamma": FreeGamma(tables, states)})):
        times = []
        for seed in (0, 1):  # the first compiles; the second is the warm fit
            start = time.perf_counter()
            fit_arrays(F, actions, eta=30.0, seed=seed, **extra)
            times.append(time.perf_counter() - start)
        out[name] = {"cold": times[0], "warm": times[1]}
    return out


def main() -> None:
    """Print the three measurements."""
    import warnings

    warnings.simplefilter("ignore")
    tables = bm.gamma_qtables()
    err = spline_error(tables)
    errors = dict(zip(tables.names, err.round(5).tolist(), strict=True))
    print("spline error / value range at off-grid gamma:", errors)
    world = bm.WorldConfig().with_gamma(GAMMA)
    study = bm.simulate_study((0.5, 0.3, 0.2), 30.0, n_trials=4, n_steps=300, seed=0, config=world)
    states = study.steps[[f"s_{m}" for m in tables.names]].to_numpy()
    actions = study.steps["action"].to_numpy()
    g = gradient_costs(tables, states, actions)
    print(
        "gradient at T=1200 (us): "
        + ", ".join(f"{k} {v * 1e6:.0f}" for k, v in g.items())
        + f"; spline/fixed {g['spline'] / g['fixed']:.2f}, "
        f"value iteration/fixed {g['value iteration'] / g['fixed']:.0f}"
    )
    f = fit_costs(tables, states, actions)
    print(
        f"NUTS fit at T=1200 (s): fixed gamma warm {f['fixed']['warm']:.2f} "
        f"(cold {f['fixed']['cold']:.2f}), free gamma warm {f['free']['warm']:.2f} "
        f"(cold {f['free']['cold']:.2f}); ratio warm {f['free']['warm'] / f['fixed']['warm']:.2f}"
        f", cold {f['free']['cold'] / f['fixed']['cold']:.2f}"
    )


if __name__ == "__main__":
    main()
