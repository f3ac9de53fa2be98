"""float32 (JAX's default, what the package runs in) against float64.

- log-likelihood and its gradient at many parameter values, float32 against float64, for
  data of increasing length (the rounding error of a sum grows with T), and the error of
  log-likelihood *differences* between points about 1 % apart, which is what NUTS's
  acceptance step and Gridwalk's Metropolis ratio use;
- one warm NUTS fit in each precision, same data and seed: posterior means compared in MCSE
  units, and the time each takes;
- the cost of one log-likelihood gradient in each precision.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import bayes_modirl.inference as bi
from benchmarks import data
from benchmarks.bench_single import gradient_seconds
from benchmarks.config import Context
from benchmarks.measure import repeat
from benchmarks.posterior import agreement, summarize_draws
from benchmarks.report import Result

__all__ = ["GROUP", "run"]

GROUP = "float32"
N_POINTS = 200


def _tiled(T: int) -> tuple[np.ndarray, np.ndarray]:
    """T steps: the default world's data, repeated when T exceeds 1,200."""
    F, actions = data.world_data(min(T, 1200), seed=3)
    reps = -(-T // len(actions))
    return np.tile(F, (reps, 1, 1))[:T], np.tile(actions, reps)[:T]


def _loglik_and_grad(F: np.ndarray, actions: np.ndarray, w: np.ndarray, eta: np.ndarray):
    one = jax.value_and_grad(lambda F, a, w, e: bi.log_likelihood(F, a, w, e), argnums=(2, 3))
    fn = jax.jit(jax.vmap(one, in_axes=(None, None, 0, 0)))
    value, (gw, geta) = fn(F, actions, jnp.asarray(w), jnp.asarray(eta))
    return np.asarray(value, np.float64), np.asarray(gw, np.float64), np.asarray(geta, np.float64)


def run(ctx: Context) -> list[Result]:
    """Log-likelihood errors, posterior agreement and speed of float32 against float64."""
    s = ctx.sizes
    rng = np.random.default_rng(0)
    w = rng.dirichlet(np.ones(3), size=N_POINTS)
    eta = np.exp(rng.uniform(np.log(1.0), np.log(100.0), size=N_POINTS))
    # Each point's neighbour, about 1 % away (a leapfrog step or a posterior sd): NUTS and
    # Metropolis use differences of log L between such points, not log L itself.
    w_near = w * np.exp(0.01 * rng.normal(size=w.shape))
    w = np.concatenate([w, w_near / w_near.sum(axis=1, keepdims=True)])
    eta = np.concatenate([eta, eta * np.exp(0.01 * rng.normal(size=N_POINTS))])
    results, details = [], {}
    for T in s.precision_steps:
        F, actions = _tiled(T)
        v32, gw32, ge32 = _loglik_and_grad(
            jnp.asarray(F, jnp.float32),
            jnp.asarray(actions),
            w.astype(np.float32),
            eta.astype(np.float32),
        )
        with jax.enable_x64(True):
            v64, gw64, ge64 = _loglik_and_grad(jnp.asarray(F), jnp.asarray(actions), w, eta)
            grad64 = gradient_seconds(F, actions)
        grad32 = gradient_seconds(F.astype(np.float32), actions)
        g64 = np.concatenate([gw64, ge64[:, None]], axis=1)
        g32 = np.concatenate([gw32, ge32[:, None]], axis=1)
        grad_err = np.linalg.norm(g32 - g64, axis=1) / np.linalg.norm(g64, axis=1)
        err = v32 - v64
        diff_err = np.abs(err[N_POINTS:] - err[:N_POINTS])
        case = f"T={T}"
        results += [
            Result(
                GROUP,
                f"{case}: max |log L32 - log L64|",
                float(np.max(np.abs(err))),
                "nats",
                note=f"relative {np.max(np.abs(err / v64)):.1e}, {2 * N_POINTS} (w, eta)",
            ),
            Result(
                GROUP,
                f"{case}: max error of log L differences, 1 % apart",
                float(np.max(diff_err)),
                "nats",
                "<= 0.1",
            ),
            Result(GROUP, f"{case}: max relative gradient error", float(np.max(grad_err)), ""),
            Result(GROUP, f"{case}: gradient time float64 / float32", grad64 / grad32, "x"),
        ]
        details[case] = {
            "max_abs_loglik_diff": float(np.max(np.abs(err))),
            "max_rel_loglik_diff": float(np.max(np.abs(err / v64))),
            "max_neighbour_difference_error": float(np.max(diff_err)),
            "max_rel_grad_err": float(np.max(grad_err)),
            "gradient_seconds_float32": grad32,
            "gradient_seconds_float64": grad64,
        }

    F, actions = data.world_data(s.nuts_steps, seed=0)
    opts = {
        "draws": s.draws,
        "warmup": s.warmup,
        "chains": s.chains,
        "log_likelihood": False,
        "posterior_predictive": False,
    }

    def fit(_: int) -> dict:
        dt = bi.run_nuts(F, actions, **bi.nuts_arguments(seed=5, **opts))
        post = dt["posterior"].dataset
        return summarize_draws(w=post["w"].values, eta=post["eta"].values)

    fit(0)
    t32, (p32,) = repeat(fit, 1)
    with jax.enable_x64(True):
        fit(0)
        t64, (p64,) = repeat(fit, 1)
    case = f"NUTS, T={s.nuts_steps}"
    results += [
        Result(
            GROUP,
            f"{case}: float32 vs float64 means, max |z|",
            agreement(p32, p64),
            "",
            "<= 4",
            "same data",
        ),
        Result(GROUP, f"{case}: warm time float64 / float32", t64[0].wall / t32[0].wall, "x"),
    ]
    details[case] = {
        "float32": p32,
        "float64": p64,
        "seconds_float32": t32[0].wall,
        "seconds_float64": t64[0].wall,
    }
    ctx.details[GROUP] = details
    return results
