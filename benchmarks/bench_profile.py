"""Where a warm NUTS fit spends its time, and what three candidate changes would buy.

A warm single-subject fit costs about (leapfrog steps) x (one log-likelihood gradient) plus
NUTS's tree bookkeeping (see the breakdown rows of ``single-fit``). This benchmark measures
the levers on each factor, on the same data (T = ``nuts_steps``):

- *fewer leapfrog steps*: NumPyro's NUTS with a dense mass matrix against the diagonal one
  the package uses (``numpyro.infer.MCMC``, one chain, the package's model and settings);
- *a cheaper gradient*: the log-likelihood with the chosen-action term summed once (it is
  linear in ``beta = eta * w``) and a hand-written reverse-mode rule for the log-sum-exp
  term, against :func:`bayes_modirl.inference.log_likelihood` under :func:`jax.grad`;
- *fewer rows*: the number of distinct feature rows, which bounds what collapsing repeated
  rows into counts (an exact sufficient statistic) saves.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from numpyro.infer import MCMC, NUTS

import bayes_modirl.inference as bi
from benchmarks import data
from benchmarks.bench_single import gradient_seconds
from benchmarks.config import Context
from benchmarks.report import Result

__all__ = ["GROUP", "run", "suffstat_log_likelihood"]

GROUP = "nuts-profile"


def suffstat_log_likelihood(F: jax.Array, actions: jax.Array, w: jax.Array, eta: jax.Array):
    """The joint-softmax log-likelihood written for a cheap gradient (candidate, not used).

    ``log L = beta . S - sum_t logsumexp_a (F_t beta)`` with ``beta = eta * w`` and
    ``S = sum_t F[t, :, a_t]``; the gradient of the second term is ``sum_t p_t . F_t``, given
    to JAX directly so that the backward pass reuses the forward softmax.

    Parameters
    ----------
    F : jax.Array, shape (T, N, A)
    actions : jax.Array of int, shape (T,)
    w : jax.Array, shape (N,)
    eta : jax.Array, shape ()

    Returns
    -------
    jax.Array, shape ()
    """
    T, N, A = F.shape
    rows = jnp.transpose(F, (0, 2, 1)).reshape(T * A, N)
    chosen = jnp.take_along_axis(F, actions[:, None, None], axis=2)[..., 0].sum(axis=0)

    @jax.custom_vjp
    def log_norm(beta):
        return jnp.sum(jax.nn.logsumexp((rows @ beta).reshape(T, A), axis=-1))

    def forward(beta):
        logits = (rows @ beta).reshape(T, A)
        p = jax.nn.softmax(logits, axis=-1)
        return jnp.sum(jax.nn.logsumexp(logits, axis=-1)), p.reshape(T * A)

    def backward(p, g):
        return (g * (p @ rows),)

    log_norm.defvjp(forward, backward)
    beta = eta * w
    return jnp.dot(chosen, beta) - log_norm(beta)


def _leapfrogs(F: np.ndarray, actions: np.ndarray, dense: bool, warmup: int, draws: int):
    mcmc = MCMC(
        NUTS(bi.modirl_model, dense_mass=dense),
        num_warmup=warmup,
        num_samples=draws,
        num_chains=1,
        progress_bar=False,
    )
    start = time.perf_counter()
    mcmc.run(jax.random.key(0), F, actions, extra_fields=("num_steps",))
    seconds = time.perf_counter() - start
    steps = np.asarray(mcmc.get_extra_fields()["num_steps"])
    w = np.asarray(mcmc.get_samples()["w"])
    return float(steps.mean()), seconds, w.mean(axis=0)


def run(ctx: Context) -> list[Result]:
    """Leapfrog steps (diagonal vs dense mass), gradient cost (two forms), distinct rows."""
    s = ctx.sizes
    F, actions = data.world_data(s.nuts_steps, seed=0)
    T = len(actions)
    case = f"T={T}"
    diag = _leapfrogs(F, actions, False, s.warmup, s.draws)
    dense = _leapfrogs(F, actions, True, s.warmup, s.draws)
    current = gradient_seconds(F, actions)
    Fj, aj = jnp.asarray(F), jnp.asarray(actions)
    w0, eta0 = jnp.asarray(data.W_TRUE, Fj.dtype), jnp.asarray(data.ETA, Fj.dtype)
    check = abs(
        float(suffstat_log_likelihood(Fj, aj, w0, eta0))
        - float(bi.log_likelihood(Fj, aj, w0, eta0))
    )
    candidate = gradient_seconds(F, actions, loglik=suffstat_log_likelihood)
    distinct = len(np.unique(F.reshape(T, -1), axis=0))
    results = [
        Result(GROUP, f"{case}: leapfrog steps per draw, diagonal mass", diag[0], ""),
        Result(GROUP, f"{case}: leapfrog steps per draw, dense mass", dense[0], ""),
        Result(
            GROUP,
            f"{case}: dense / diagonal mass, fit time",
            dense[1] / diag[1],
            "x",
            note="1 chain, compilation included",
        ),
        Result(GROUP, f"{case}: gradient, package form", current * 1e6, "us"),
        Result(
            GROUP,
            f"{case}: gradient, summed chosen term + own VJP",
            candidate * 1e6,
            "us",
            note=f"same log L to {check:.1e}",
        ),
        Result(GROUP, f"{case}: distinct feature rows", distinct, "", note=f"of {T} steps"),
    ]
    ctx.details[GROUP] = {
        "diagonal": {"leapfrogs_per_draw": diag[0], "seconds": diag[1], "w_mean": diag[2]},
        "dense": {"leapfrogs_per_draw": dense[0], "seconds": dense[1], "w_mean": dense[2]},
        "gradient_seconds": {"package": current, "candidate": candidate},
        "distinct_rows": distinct,
    }
    return results
