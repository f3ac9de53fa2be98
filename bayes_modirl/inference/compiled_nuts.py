"""NUTS on any NumPyro model as one compiled program, reused for new data of the same shape.

:func:`compile_nuts` returns a :func:`jax.jit`-compiled function ``sample(key, *model_args)``
that runs warm-up and sampling of every chain. The model's arguments are traced, so calling it
again with new arrays of the same shapes and dtypes reuses the compiled program and costs
only the sampling arithmetic. ``numpyro.infer.MCMC`` retraces (and so recompiles) its
collection loop on every ``run``, which costs seconds per fit; repeated fits of one model,
as in simulation-based calibration, avoid that here. Bind static settings of the model (for
instance ``n_groups`` of :func:`~bayes_modirl.inference.hierarchical.hierarchical_model`)
with :func:`functools.partial` before compiling.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
from numpyro.infer.hmc import hmc
from numpyro.infer.util import initialize_model

__all__ = ["compile_nuts"]

Sampler = Callable[..., tuple[dict[str, jax.Array], dict[str, jax.Array]]]


def compile_nuts(
    model: Callable[..., None],
    *,
    warmup: int,
    draws: int,
    chains: int = 1,
    target_accept: float = 0.8,
    max_tree_depth: int = 10,
    sites: Sequence[str] | None = None,
) -> Sampler:
    """Build a compiled NUTS sampler for ``model``.

    Parameters
    ----------
    model : callable
        A NumPyro model; its positional arguments become the sampler's ``model_args``.
    warmup, draws, chains : int
        Warm-up (adaptation) iterations and kept draws per chain, and the number of chains
        (run one after another with :func:`jax.lax.map`).
    target_accept : float, default 0.8
        Target acceptance probability of the step-size adaptation.
    max_tree_depth : int, default 10
        Maximum NUTS tree depth.
    sites : sequence of str, optional
        Sample and deterministic sites to return (default: all of them).

    Returns
    -------
    callable
        ``sample(key, *model_args) -> (values, stats)``: ``values`` maps each site to its
        constrained draws of shape (C, D, ...); ``stats`` holds ``diverging``, ``n_steps``
        and ``acceptance_rate``, each of shape (C, D).
    """
    if min(draws, chains) < 1 or warmup < 0:
        raise ValueError("draws and chains must be positive and warmup non-negative")
    keep = None if sites is None else tuple(sites)

    @jax.jit
    def sample(key: jax.Array, *model_args):
        def one_chain(chain_key: jax.Array):
            init_key, run_key = jax.random.split(chain_key)
            info = initialize_model(init_key, model, model_args=model_args)
            init_kernel, sample_kernel = hmc(info.potential_fn, algo="NUTS")
            state = init_kernel(
                info.param_info,
                warmup,
                target_accept_prob=target_accept,
                max_tree_depth=max_tree_depth,
                rng_key=run_key,
            )

            def step(s, _):
                s = sample_kernel(s)
                stats = {
                    "diverging": s.diverging,
                    "n_steps": s.num_steps,
                    "acceptance_rate": s.accept_prob,
                }
                return s, (s.z, stats)

            _, (z, stats) = jax.lax.scan(step, state, None, length=warmup + draws)
            z, stats = jax.tree.map(lambda x: x[warmup:], (z, stats))
            values = jax.vmap(info.postprocess_fn)(z)
            if keep is not None:
                values = {k: values[k] for k in keep}
            return values, stats

        return jax.lax.map(one_chain, jax.random.split(key, chains))

    return sample
