"""The one NUTS core: a NumPyro model's chains as one pure, compilable function.

Every NUTS fit of the package -- a single fit (:func:`~bayes_modirl.inference.nuts.run_nuts`),
recovery batches (:func:`~bayes_modirl.inference.nuts_batch.run_nuts_batch`), calibration,
hierarchical cohorts (:func:`~bayes_modirl.inference.chains.sample_chains`) and the sparse
likelihood (:func:`~bayes_modirl.inference.latent.sample_latent`) -- runs the chains that
:func:`chains_program` builds:

- one key convention: chain ``c`` starts from ``fold_in(key, c)`` (:func:`chain_keys`), so its
  draws do not depend on how many chains run beside it, nor on how they are run;
- one set of sampler statistics, named as ArviZ names them (:data:`STATS`);
- one program: warm-up and draws in a single :func:`jax.lax.scan` (the NUTS kernel is compiled
  once, not twice), the chains one after another (:func:`jax.lax.map`) or in lockstep
  (:func:`jax.vmap`). The model's arguments, its starting values and its starting metric are
  traced, so a second fit with arrays of the same shapes reuses the compiled program
  (``numpyro.infer.MCMC`` retraces its collection loop on every ``run``).

Progress: with ``report=True`` the program calls back to the host every
:data:`REPORT_EVERY` iterations of each chain (:func:`jax.debug.callback`); the calls reach the
function given to :func:`reporting` while it is active.

Where the chains run (threads in this process, worker processes, or one thread) is the
caller's choice of how to share the cores: :mod:`~bayes_modirl.inference.nuts` (threads) and
:mod:`~bayes_modirl.inference.chains` (processes) both run this program.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
from numpyro.infer.hmc import hmc
from numpyro.infer.initialization import init_to_uniform, init_to_value
from numpyro.infer.util import initialize_model

__all__ = [
    "CHAIN_METHODS",
    "REPORT_EVERY",
    "STATS",
    "NutsSettings",
    "chain_keys",
    "chains_program",
    "compile_nuts",
    "progress_bar",
    "reporting",
]

ChainMethod = Literal["parallel", "sequential", "vectorized"]
CHAIN_METHODS: tuple[str, ...] = ("parallel", "sequential", "vectorized")

STATS: tuple[str, ...] = (
    "diverging",
    "n_steps",
    "acceptance_rate",
    "energy",
    "lp",
    "step_size",
)
"""Sampler statistics of every draw, each of shape (C, D)."""

REPORT_EVERY: int = 10
"""Iterations of a chain between two progress calls (see :func:`reporting`)."""


@dataclasses.dataclass(frozen=True)
class NutsSettings:
    """How NUTS runs: the same for every chain of a fit.

    Attributes
    ----------
    warmup, draws, chains : int
        Warm-up (adaptation) iterations and kept draws per chain, and the number of chains.
    target_accept : float
        Target acceptance probability of the step-size adaptation.
    max_tree_depth : int
        Maximum NUTS tree depth.
    dense_mass : bool
        Adapt a dense mass matrix (``False``: diagonal).
    chain_method : {"parallel", "sequential", "vectorized"}
        ``"parallel"``: share the chains out over the CPU cores (threads or worker
        processes, as the runner finds best), each running its chains one after another;
        ``"sequential"``: all one after another in the calling thread; ``"vectorized"``: in
        lockstep (:func:`jax.vmap`, for accelerators). The draws do not depend on it.
    """

    warmup: int = 500
    draws: int = 1000
    chains: int = 4
    target_accept: float = 0.8
    max_tree_depth: int = 10
    dense_mass: bool = False
    chain_method: ChainMethod = "parallel"

    def __post_init__(self) -> None:
        if min(self.draws, self.chains) < 1 or self.warmup < 0:
            raise ValueError("draws and chains must be positive and warmup non-negative")
        if not 0 < self.target_accept < 1:
            raise ValueError(f"target_accept must lie in (0, 1), got {self.target_accept}")
        if self.chain_method not in CHAIN_METHODS:
            raise ValueError(
                f"chain_method must be one of {', '.join(map(repr, CHAIN_METHODS))}, "
                f"got {self.chain_method!r}"
            )

    @property
    def vectorized(self) -> bool:
        """Whether the chains run in lockstep."""
        return self.chain_method == "vectorized"


def chain_keys(key: jax.Array, chains: int, first: int = 0) -> jax.Array:
    """The starting keys of chains ``first .. first + chains - 1``: ``fold_in(key, c)``.

    Returns
    -------
    jax.Array, shape (chains,)
    """
    return jax.vmap(lambda c: jax.random.fold_in(key, c))(jnp.arange(first, first + chains))


_reporters: dict[int, Callable[[int, int], None]] = {}
_reporter_ids = itertools.count(1)
_reporter_lock = threading.Lock()


def _tick(token: jax.Array, chain: jax.Array, iteration: jax.Array) -> None:
    report = _reporters.get(int(token))
    if report is not None:
        report(int(chain), int(iteration))


@contextlib.contextmanager
def reporting(report: Callable[[int, int], None]) -> Iterator[int]:
    """Route the progress calls of programs built with ``report=True`` to ``report``.

    Yields the token to pass to the program (its ``token`` argument); ``report(chain,
    iteration)`` is then called every :data:`REPORT_EVERY` iterations of each chain and at
    its last one, from a host thread of JAX's.
    """
    with _reporter_lock:
        token = next(_reporter_ids)
        _reporters[token] = report
    try:
        yield token
    finally:
        with _reporter_lock:
            _reporters.pop(token, None)


@contextlib.contextmanager
def progress_bar(settings: NutsSettings, enabled: bool, desc: str = "NUTS") -> Iterator[int]:
    """A progress bar over every chain's iterations, fed by a program's progress calls.

    Yields the :func:`reporting` token to pass to a program built with ``report=True``
    (0, no bar, when not ``enabled``).
    """
    if not enabled:
        yield 0
        return
    from tqdm.auto import tqdm

    bar = tqdm(
        total=settings.chains * (settings.warmup + settings.draws),
        desc=desc,
        unit="it",
        smoothing=0.1,
    )
    done: dict[int, int] = {}
    lock = threading.Lock()

    def advance(chain: int, iteration: int) -> None:
        with lock:
            bar.update(iteration - done.get(chain, 0))
            done[chain] = iteration

    try:
        with reporting(advance) as token:
            yield token
            jax.effects_barrier()  # the last progress calls arrive before the bar closes
    finally:
        bar.close()


def _kernel_options(
    settings: NutsSettings, inverse_mass: dict[tuple[str, ...], jax.Array] | None
) -> dict[str, Any]:
    """The keyword options of NumPyro's NUTS ``init_kernel`` for ``settings``.

    Parameters
    ----------
    settings : NutsSettings
        Step-size target, tree depth and whether the metric is dense.
    inverse_mass : dict, optional
        Starting variances of a diagonal metric in blocks, ``{(site,): array (D_site,)}``;
        ``None``: NumPyro's unit start, dense or diagonal as ``settings`` says.

    Returns
    -------
    dict
        ``target_accept_prob``, ``max_tree_depth``, ``dense_mass`` and, with
        ``inverse_mass``, ``inverse_mass_matrix``.
    """
    options: dict[str, Any] = {
        "target_accept_prob": settings.target_accept,
        "max_tree_depth": settings.max_tree_depth,
        "dense_mass": settings.dense_mass,
    }
    if inverse_mass is not None:  # a diagonal metric in blocks per site
        options.update(dense_mass=[], inverse_mass_matrix=inverse_mass)
    return options


def chains_program(
    model: Callable[..., None],
    settings: NutsSettings,
    *,
    sites: Sequence[str] | None = None,
    model_kwargs: dict[str, Any] | None = None,
    report: bool = False,
) -> Callable[..., tuple[dict[str, jax.Array], dict[str, jax.Array]]]:
    """The chains of NUTS on ``model`` as one pure function, ready for :func:`jax.jit`.

    Parameters
    ----------
    model : callable
        A NumPyro model; its positional arguments become the program's ``model_args``.
    settings : NutsSettings
        Warm-up, draws, step-size target, tree depth, metric, lockstep or not. The number of
        chains is the length of the keys given to the program.
    sites : sequence of str, optional
        Sample and deterministic sites to return (default: all of them; a name the model
        does not have is skipped).
    model_kwargs : dict, optional
        Static keyword arguments of the model.
    report : bool, default False
        Call back to the host with the progress of every chain (see :func:`reporting`).

    Returns
    -------
    callable
        ``program(keys, token, init_values, inverse_mass_matrix, chain_ids, *model_args) ->
        (values, stats)``. ``keys`` (C,) are the chains' starting keys (:func:`chain_keys`)
        and ``chain_ids`` (C,) their numbers (for the progress calls; ``token`` is the
        :func:`reporting` token, 0 without one). ``init_values`` maps some sites to their
        starting (constrained) values, the same in every chain, and ``inverse_mass_matrix``
        gives the diagonal metric's starting variances in blocks, ``{(site,): array}``;
        either may be ``None`` (NumPyro's defaults: uniform in (−2, 2) on the
        unconstrained scale, and a unit metric). ``values`` maps each site to its
        constrained draws (C, D, ...), ``stats`` each of :data:`STATS` to (C, D).
    """
    s = settings
    kwargs = dict(model_kwargs or {})
    keep = None if sites is None else tuple(sites)
    total = s.warmup + s.draws

    def one_chain(chain_key, chain_id, token, init_values, inverse_mass, model_args):
        # NumPyro's own split: the second key finds the start, the first drives the chain
        run_key, init_key = jax.random.split(chain_key)
        strategy = init_to_uniform if init_values is None else init_to_value(values=init_values)
        info = initialize_model(
            init_key, model, init_strategy=strategy, model_args=model_args, model_kwargs=kwargs
        )
        init_kernel, sample_kernel = hmc(info.potential_fn, algo="NUTS")
        options = _kernel_options(s, inverse_mass)
        state = init_kernel(info.param_info, s.warmup, rng_key=run_key, **options)

        def step(st, i):
            st = sample_kernel(st)
            if report:
                done = (i + 1) % REPORT_EVERY == 0
                jax.lax.cond(
                    done | (i + 1 == total),
                    lambda: jax.debug.callback(_tick, token, chain_id, i + 1),
                    lambda: None,
                )
            stats = {
                "diverging": st.diverging,
                "n_steps": st.num_steps,
                "acceptance_rate": st.accept_prob,
                "energy": st.energy,
                "lp": -st.potential_energy,
                "step_size": st.adapt_state.step_size,
            }
            return st, (st.z, stats)

        _, (z, stats) = jax.lax.scan(step, state, jnp.arange(total))
        z, stats = jax.tree.map(lambda x: x[s.warmup :], (z, stats))
        values = jax.vmap(info.postprocess_fn)(z)
        if keep is not None:
            values = {k: values[k] for k in keep if k in values}
        return values, stats

    def program(keys, token, init_values, inverse_mass, chain_ids, *model_args):
        def run(kc):
            return one_chain(kc[0], kc[1], token, init_values, inverse_mass, model_args)

        if s.vectorized:
            return jax.vmap(run)((keys, chain_ids))
        return jax.lax.map(run, (keys, chain_ids))

    return program


Sampler = Callable[..., tuple[dict[str, jax.Array], dict[str, jax.Array]]]


def compile_nuts(
    model: Callable[..., None],
    settings: NutsSettings,
    *,
    sites: Sequence[str] | None = None,
) -> Sampler:
    """A compiled NUTS sampler for ``model``, reused for new data of the same shape.

    Bind static settings of the model (for instance ``n_groups`` of
    :func:`~bayes_modirl.inference.hierarchical.hierarchical_model`) with
    :func:`functools.partial` before compiling.

    Parameters
    ----------
    model : callable
        A NumPyro model; its positional arguments become the sampler's ``model_args``.
    settings : NutsSettings
        The sampler's settings; the chains run one after another in the program, or in
        lockstep with ``chain_method="vectorized"``.
    sites : sequence of str, optional
        Sample and deterministic sites to return (default: all of them).

    Returns
    -------
    callable
        ``sample(key, *model_args) -> (values, stats)``: ``values`` maps each site to its
        constrained draws of shape (C, D, ...); ``stats`` holds each of :data:`STATS`,
        shape (C, D). Chain ``c`` starts from ``fold_in(key, c)``.
    """
    program = chains_program(model, settings, sites=sites)
    chains = settings.chains

    @jax.jit
    def sample(key: jax.Array, *model_args):
        ids = jnp.arange(chains)
        return program(chain_keys(key, chains), 0, None, None, ids, *model_args)

    return sample
