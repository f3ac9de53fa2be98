r"""Gridwalk: Metropolis--Hastings on a delta-grid of the weight simplex (paper Algorithm 1).

The grid
--------
With ``K = 1/delta`` (an integer), the grid is every ``w = k / K`` whose integer *counts*
``k`` (N,) are non-negative and sum to ``K``: ``C(K + N - 1, N - 1)`` points, for any number
of modules N. :func:`grid_counts` lists them in the colexicographic order of their
stars-and-bars bar positions, so the index of any point is computed from its counts
(:func:`grid_index`) without a lookup table.

The prior on the grid
---------------------
A Dirichlet density cannot be used on the grid as it is: for ``alpha < 1`` it is infinite on
the faces of the simplex, where the grid has points. The package uses the Dirichlet's own
discretisation: the *Dirichlet-multinomial* probability of the counts,

.. math::

    P(k) = \frac{K!}{\prod_n k_n!}
           \frac{\Gamma(\sum_n \alpha_n)}{\Gamma(K + \sum_n \alpha_n)}
           \prod_n \frac{\Gamma(k_n + \alpha_n)}{\Gamma(\alpha_n)},

i.e. the law of the grid point reached by drawing ``w ~ Dirichlet(alpha)`` and rounding it
to the grid by ``K`` multinomial draws with probabilities ``w``. It is finite and positive for
every ``alpha > 0`` (``alpha < 1`` puts more mass on the faces, the discrete analogue of a
sparsity prior), it is exchangeable in the modules, it is uniform over the grid for
``alpha = 1`` (so that the grid posterior is the normalised likelihood, as in the paper), and
``k / K`` converges in law to ``Dirichlet(alpha)`` as ``delta -> 0``.

The sampler
-----------
Written like BlackJAX's ``mcmc/random_walk.py``: :func:`init` builds a
:class:`GridwalkState`, :func:`build_kernel` returns a pure ``kernel(rng_key, state,
logdensity_fn) -> (state, info)``. Two symmetric proposals:

- ``"uniform"``: a grid point drawn uniformly from the whole grid, independently of the
  current one -- Algorithm 1's line 4 as printed ("pick random weights on the grid");
- ``"neighbour"``: PolicyWalk's local move, ``delta`` taken from one module and given to
  another (an ordered pair drawn uniformly); a move that would leave the simplex is rejected.

Both are symmetric, so the acceptance probability is the posterior ratio of line 6, and both
leave the grid posterior invariant. :func:`run_gridwalk` draws each chain's start from the
grid prior (line 1), runs several chains with :func:`jax.vmap`, and returns the same DataTree
as NUTS. When the grid is small enough, the log posterior of every grid point is computed once
and the chains only index that table. :func:`grid_posterior` enumerates the exact grid
posterior for reference.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr
from jax.scipy.special import gammaln
from jax.typing import ArrayLike

from bayes_modirl.errors import InputError
from bayes_modirl.inference._datatree import build_datatree, fit_attrs
from bayes_modirl.inference._validate import check_alpha, check_data, check_eta, check_modules
from bayes_modirl.inference.batch import BatchEstimate, batch_seeds, check_batch, map_chunks
from bayes_modirl.inference.likelihood import log_likelihood
from bayes_modirl.inference.model import ModelOptions

__all__ = [
    "GridPosterior",
    "GridwalkInfo",
    "GridwalkSettings",
    "GridwalkState",
    "build_kernel",
    "grid_counts",
    "grid_index",
    "grid_log_prior",
    "grid_posterior",
    "grid_units",
    "gridwalk_arguments",
    "init",
    "run_gridwalk",
    "run_gridwalk_batch",
    "simplex_grid",
]

Proposal = Literal["uniform", "neighbour"]
LogDensityFn = Callable[[jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class GridwalkSettings:
    """How Gridwalk runs (see :func:`run_gridwalk`).

    Attributes
    ----------
    delta : float
        Grid step; ``1/delta`` must be an integer.
    proposal : {"neighbour", "uniform"}
        Neighbour moves (PolicyWalk) or the printed independence proposal.
    draws, warmup, chains : int
        Kept draws and discarded burn-in steps per chain, and number of chains (run in
        parallel with :func:`jax.vmap`).
    cache : bool, optional
        Tabulate the log posterior of every grid point once and let the chains index it.
        Default: when the grid has no more points than the chains make proposals (and at
        most four million).
    """

    delta: float = 0.05
    proposal: Proposal = "neighbour"
    draws: int = 5000
    warmup: int = 1000
    chains: int = 4
    cache: bool | None = None

    def __post_init__(self) -> None:
        if min(self.draws, self.chains) < 1 or self.warmup < 0:
            raise ValueError("draws and chains must be positive and warmup non-negative")


def gridwalk_arguments(**options: Any) -> dict[str, Any]:
    """The arguments of :func:`run_gridwalk` from flat keyword options, as ``fit`` takes
    them: ``delta``, ``proposal``, ``draws``, ``warmup``, ``chains`` and ``cache`` go into
    ``sampler``, ``log_likelihood`` / ``posterior_predictive`` into ``pointwise``; the rest
    stay as they are."""
    names = [f.name for f in dataclasses.fields(GridwalkSettings)]
    sampler = GridwalkSettings(**{k: options.pop(k) for k in names if k in options})
    flags = [options.pop(k) for k in ("log_likelihood", "posterior_predictive") if k in options]
    if flags:  # both groups or neither: either one asked for gives both
        options["pointwise"] = any(flags)
    return {"sampler": sampler, **options}


_MAX_CACHED_POINTS = 4_000_000
"""Largest grid whose log posterior is tabulated (4 bytes a point)."""


# --------------------------------------------------------------------------- the grid


def grid_units(delta: float) -> int:
    """Number of grid steps ``K = 1/delta`` across the simplex.

    Raises
    ------
    InputError
        If ``1/delta`` is not (within 1e-9) a positive integer.
    """
    if not np.isfinite(delta) or not 0 < delta <= 1:
        raise InputError(f"delta must lie in (0, 1], got {delta}")
    units = round(1.0 / delta)
    if abs(units * delta - 1.0) > 1e-9:
        raise InputError(
            f"1/delta must be an integer so that the grid reaches the vertices, got delta={delta}"
        )
    return units


def _binomials(n_units: int, n_modules: int) -> np.ndarray:
    """``C(m, r)`` for ``m < K + N`` and ``r < N``, shape (K + N, N)."""
    return np.array(
        [[math.comb(m, r) for r in range(n_modules)] for m in range(n_units + n_modules)],
        dtype=np.int64,
    )


def grid_index(counts: ArrayLike, n_units: int) -> np.ndarray | jax.Array:
    """Position of grid points in the order of :func:`grid_counts`.

    The counts ``k`` map to the stars-and-bars bar positions ``p_j = j + k_0 + ... + k_j``
    (``j < N - 1``); the index is their combinatorial-number-system rank
    ``sum_j C(p_j, j + 1)``. Works on NumPy arrays and, inside :func:`jax.jit`, on JAX arrays.

    Parameters
    ----------
    counts : array_like of int, shape (..., N)
        Grid counts (non-negative, summing to ``n_units``).
    n_units : int
        ``K = 1/delta``.

    Returns
    -------
    array of int, shape (...)
    """
    xp = jnp if isinstance(counts, jax.Array) else np
    counts = xp.asarray(counts)
    n_modules = counts.shape[-1]
    binomials = _binomials(n_units, n_modules)
    if xp is jnp:
        binomials = jnp.asarray(binomials.astype(np.int32))
    j = xp.arange(n_modules - 1)
    bars = j + xp.cumsum(counts[..., :-1], axis=-1)
    return xp.sum(binomials[bars, j + 1], axis=-1)


def _counts_between(bars: ArrayLike, size: int) -> np.ndarray | jax.Array:
    """Stars and bars: counts (..., N) between sorted bar positions (..., N - 1) in [0, size)."""
    xp = jnp if isinstance(bars, jax.Array) else np
    lead = bars.shape[:-1]
    edges = xp.concatenate([xp.full((*lead, 1), -1), bars, xp.full((*lead, 1), size)], axis=-1)
    return (xp.diff(edges, axis=-1) - 1).astype(xp.int32)


def grid_counts(n_modules: int, delta: float) -> np.ndarray:
    """Integer counts of every grid point, in index order.

    Parameters
    ----------
    n_modules : int
        Number of modules N.
    delta : float
        Grid step; ``1/delta`` must be an integer K.

    Returns
    -------
    numpy.ndarray of int32, shape (G, N)
        ``G = C(K + N - 1, N - 1)`` rows of non-negative integers summing to K; the weights
        are ``counts * delta``. Row ``i`` has :func:`grid_index` ``i``.
    """
    n_units = grid_units(delta)
    size = n_units + n_modules - 1
    combos = list(itertools.combinations(range(size), n_modules - 1))
    bars = np.array(combos, dtype=np.int64).reshape(len(combos), n_modules - 1)
    counts = _counts_between(bars, size)
    order = grid_index(counts, n_units)
    out = np.empty_like(counts)
    out[order] = counts
    return out


def simplex_grid(n_modules: int, delta: float) -> np.ndarray:
    """Weights of every grid point: all ``w`` with coordinates multiples of delta summing to 1.

    Parameters
    ----------
    n_modules, delta : int, float
        As for :func:`grid_counts`.

    Returns
    -------
    numpy.ndarray of float64, shape (G, N)
    """
    return grid_counts(n_modules, delta) / grid_units(delta)


def _dm_log_pmf(counts: ArrayLike, alpha: ArrayLike) -> jax.Array:
    counts = jnp.asarray(counts)
    alpha = jnp.asarray(alpha, dtype=jnp.result_type(float))
    counts_f = counts.astype(alpha.dtype)
    n_units = jnp.sum(counts_f, axis=-1)
    a0 = jnp.sum(alpha)
    return (
        gammaln(n_units + 1)
        - jnp.sum(gammaln(counts_f + 1), axis=-1)
        + gammaln(a0)
        - gammaln(n_units + a0)
        + jnp.sum(gammaln(counts_f + alpha) - gammaln(alpha), axis=-1)
    )


def grid_log_prior(counts: ArrayLike, alpha: float | Sequence[float] = 1.0) -> np.ndarray:
    """Log prior probability of grid points: the Dirichlet-multinomial mass of their counts.

    Parameters
    ----------
    counts : array_like of int, shape (..., N)
        Grid counts (from :func:`grid_counts`).
    alpha : float or sequence of float
        Dirichlet concentration; any positive value, ``alpha < 1`` included.

    Returns
    -------
    numpy.ndarray of float64, shape (...)
        Sums to one (in probability) over the whole grid.
    """
    counts = np.asarray(counts)
    alpha_vec = check_alpha(alpha, counts.shape[-1])
    with jax.enable_x64(True):
        return np.asarray(_dm_log_pmf(counts, alpha_vec))


def _sample_grid_prior(key: jax.Array, alpha: jax.Array, n_units: int) -> jax.Array:
    """One exact draw of grid counts from the Dirichlet-multinomial prior (Polya urn)."""

    def body(i, carry):
        counts, key = carry
        key, sub = jax.random.split(key)
        n = jax.random.categorical(sub, jnp.log(alpha + counts))
        return counts.at[n].add(1), key

    counts0 = jnp.zeros(alpha.shape, dtype=jnp.int32)
    return jax.lax.fori_loop(0, n_units, body, (counts0, key))[0]


# --------------------------------------------------------------------------- the kernel


class GridwalkState(NamedTuple):
    """State of one Gridwalk chain.

    Attributes
    ----------
    position : jax.Array of int32, shape (N,)
        Grid counts of the current point (weights ``position * delta``).
    logdensity : jax.Array, shape ()
        Log posterior (up to a constant) of the current point.
    """

    position: jax.Array
    logdensity: jax.Array


class GridwalkInfo(NamedTuple):
    """Information about one Gridwalk transition.

    Attributes
    ----------
    acceptance_rate : jax.Array, shape ()
        Metropolis--Hastings acceptance probability of the proposal (0 for a proposal off
        the simplex).
    is_accepted : jax.Array of bool, shape ()
        Whether the chain moved to the proposal.
    proposal : GridwalkState
        The proposed point.
    """

    acceptance_rate: jax.Array
    is_accepted: jax.Array
    proposal: GridwalkState


def init(position: ArrayLike, logdensity_fn: LogDensityFn) -> GridwalkState:
    """Create a chain's state at a grid point.

    Parameters
    ----------
    position : array_like of int, shape (N,)
        Grid counts of the starting point.
    logdensity_fn : callable
        Maps grid counts (N,) to the log posterior (up to a constant).
    """
    position = jnp.asarray(position, dtype=jnp.int32)
    return GridwalkState(position, jnp.asarray(logdensity_fn(position)))


def _propose_uniform(n_units: int) -> Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]]:
    def propose(key: jax.Array, position: jax.Array) -> tuple[jax.Array, jax.Array]:
        n_modules = position.shape[0]
        size = n_units + n_modules - 1
        bars = jnp.sort(jax.random.choice(key, size, shape=(n_modules - 1,), replace=False))
        return _counts_between(bars, size), jnp.array(True)

    return propose


def _propose_neighbour(key: jax.Array, position: jax.Array) -> tuple[jax.Array, jax.Array]:
    n_modules = position.shape[0]
    if n_modules == 1:
        return position, jnp.array(False)
    key_to, key_from = jax.random.split(key)
    to = jax.random.randint(key_to, (), 0, n_modules)
    source = jax.random.randint(key_from, (), 0, n_modules - 1)
    source = source + (source >= to)
    valid = position[source] > 0
    return position.at[to].add(1).at[source].add(-1), valid


def build_kernel(
    proposal: Proposal = "neighbour", n_units: int | None = None
) -> Callable[[jax.Array, GridwalkState, LogDensityFn], tuple[GridwalkState, GridwalkInfo]]:
    """Build a Gridwalk transition kernel.

    Parameters
    ----------
    proposal : {"neighbour", "uniform"}
        ``"uniform"``: independence proposal uniform over the grid (Algorithm 1 as printed);
        ``"neighbour"``: move one grid step between two modules (PolicyWalk).
    n_units : int, optional
        ``K = 1/delta``; required by the uniform proposal.

    Returns
    -------
    callable
        ``kernel(rng_key, state, logdensity_fn) -> (GridwalkState, GridwalkInfo)``.
    """
    if proposal == "uniform":
        if n_units is None:
            raise ValueError("the uniform proposal needs n_units = 1/delta")
        propose = _propose_uniform(n_units)
    elif proposal == "neighbour":
        propose = _propose_neighbour
    else:
        raise InputError(f"proposal must be 'uniform' or 'neighbour', got {proposal!r}")

    def kernel(
        rng_key: jax.Array, state: GridwalkState, logdensity_fn: LogDensityFn
    ) -> tuple[GridwalkState, GridwalkInfo]:
        key_propose, key_accept = jax.random.split(rng_key)
        candidate, valid = propose(key_propose, state.position)
        candidate = jnp.where(valid, candidate, state.position)
        logdensity = jnp.where(valid, logdensity_fn(candidate), -jnp.inf)
        log_ratio = logdensity - state.logdensity
        p_accept = jnp.where(valid, jnp.exp(jnp.minimum(log_ratio, 0.0)), 0.0)
        accept = jax.random.uniform(key_accept) < p_accept
        proposal_state = GridwalkState(candidate, logdensity)
        new_state = jax.tree.map(
            lambda new, old: jnp.where(accept, new, old), proposal_state, state
        )
        return new_state, GridwalkInfo(p_accept, accept, proposal_state)

    return kernel


# --------------------------------------------------------------------------- grid tables


@partial(jax.jit, static_argnames=("factorised",))
def _log_likelihood_table(
    weights: jax.Array,
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    *,
    factorised: bool,
) -> jax.Array:
    def one(w: jax.Array) -> jax.Array:
        return log_likelihood(F, actions, w, eta, mask=mask, factorised=factorised)

    return jax.lax.map(one, weights, batch_size=256)


class GridPosterior(NamedTuple):
    """Exact posterior over the grid.

    Attributes
    ----------
    grid : numpy.ndarray, shape (G, N)
        Grid weights (see :func:`simplex_grid`).
    counts : numpy.ndarray of int32, shape (G, N)
        Grid counts.
    log_prob : numpy.ndarray of float64, shape (G,)
        Normalised log posterior probabilities.
    mean : numpy.ndarray, shape (N,)
        Posterior mean of the weights.
    sd : numpy.ndarray, shape (N,)
        Posterior standard deviation of the weights.
    """

    grid: np.ndarray
    counts: np.ndarray
    log_prob: np.ndarray
    mean: np.ndarray
    sd: np.ndarray


def _log_posterior_table(
    counts: np.ndarray,
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    eta: float,
    alpha: np.ndarray,
    factorised: bool,
) -> np.ndarray:
    n_units = int(counts[0].sum())
    ll = _log_likelihood_table(
        jnp.asarray(counts / n_units),
        jnp.asarray(F),
        jnp.asarray(actions),
        jnp.asarray(mask),
        jnp.asarray(eta),
        factorised=factorised,
    )
    return np.asarray(ll, dtype=np.float64) + grid_log_prior(counts, alpha)


def grid_posterior(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float,
    delta: float = 0.05,
    alpha: float | Sequence[float] = 1.0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
) -> GridPosterior:
    """Enumerate the exact posterior over the delta-grid (fixed eta).

    Parameters
    ----------
    F, actions : array_like, shapes (T, N, A) and (T,)
        Unit Q-values and observed actions (integers in ``[0, A)``).
    eta : float
        Fixed inverse temperature.
    delta : float, default 0.05
        Grid step.
    alpha : float or sequence of float, default 1.0
        Dirichlet concentration of the grid prior (:func:`grid_log_prior`).
    mask : array_like of bool, shape (T,), optional
        ``False`` for padding steps.
    factorised : bool, default False
        Use the paper's factorised likelihood (Eq. 14).

    Returns
    -------
    GridPosterior
    """
    F, actions, mask = check_data(F, actions, mask)
    eta = _require_eta(eta)
    alpha_vec = check_alpha(alpha, F.shape[1])
    counts = grid_counts(F.shape[1], delta)
    log_post = _log_posterior_table(counts, F, actions, mask, eta, alpha_vec, factorised)
    log_prob = log_post - np.logaddexp.reduce(log_post)
    prob = np.exp(log_prob)
    grid = counts / grid_units(delta)
    mean = prob @ grid
    sd = np.sqrt(np.maximum(prob @ (grid - mean) ** 2, 0.0))
    return GridPosterior(grid, counts, log_prob, mean, sd)


def _require_eta(eta: float | None) -> float:
    eta = check_eta(eta)
    if eta is None:
        raise InputError("Gridwalk needs a fixed eta (Algorithm 1 treats eta as known)")
    return eta


# --------------------------------------------------------------------------- the sampler


_CHAIN_STATIC = ("proposal", "n_units", "draws", "warmup", "factorised")


def _chains(
    keys: jax.Array,
    table: jax.Array | None,
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    alpha: jax.Array,
    *,
    proposal: Proposal,
    n_units: int,
    draws: int,
    warmup: int,
    factorised: bool,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Positions (C, D, N), log densities (C, D) and acceptance probabilities (C, D)."""
    if table is not None:

        def logdensity_fn(counts: jax.Array) -> jax.Array:
            return table[grid_index(counts, n_units)]
    else:

        def logdensity_fn(counts: jax.Array) -> jax.Array:
            w = counts.astype(F.dtype) / n_units
            ll = log_likelihood(F, actions, w, eta, mask=mask, factorised=factorised)
            return ll + _dm_log_pmf(counts, alpha)

    kernel = build_kernel(proposal, n_units)

    def one_chain(key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        key_init, key_warmup, key_draws = jax.random.split(key, 3)
        state = init(_sample_grid_prior(key_init, alpha, n_units), logdensity_fn)

        def burn(s: GridwalkState, k: jax.Array) -> tuple[GridwalkState, None]:
            return kernel(k, s, logdensity_fn)[0], None

        def keep(s: GridwalkState, k: jax.Array):
            s, info = kernel(k, s, logdensity_fn)
            return s, (s.position, s.logdensity, info.acceptance_rate)

        state, _ = jax.lax.scan(burn, state, jax.random.split(key_warmup, warmup))
        _, out = jax.lax.scan(keep, state, jax.random.split(key_draws, draws))
        return out

    return jax.vmap(one_chain)(keys)


_run_chains = jax.jit(_chains, static_argnames=_CHAIN_STATIC)


def _chain_keys(seed: jax.Array, chains: int) -> jax.Array:
    """The chains' keys of the fit seeded ``seed`` (as :func:`run_gridwalk` derives them)."""
    return jax.random.split(jax.random.split(jax.random.key(seed))[0], chains)


def _resolved(sampler: GridwalkSettings | None, n_modules: int) -> tuple[GridwalkSettings, int]:
    """The settings of a run on ``n_modules`` modules (default :class:`GridwalkSettings`)
    with ``cache`` decided, and the grid's number of units ``1/delta``.

    The grid's log posterior is tabulated where ``cache`` says so, or by default when the
    grid has no more points than the run makes proposals and at most
    ``_MAX_CACHED_POINTS``.
    """
    settings = sampler or GridwalkSettings()
    n_units = grid_units(settings.delta)
    cache = settings.cache
    if cache is None:
        n_points = math.comb(n_units + n_modules - 1, n_modules - 1)
        proposals = settings.chains * (settings.draws + settings.warmup)
        cache = n_points <= min(proposals, _MAX_CACHED_POINTS)
    return dataclasses.replace(settings, cache=bool(cache)), n_units


def _chain_options(settings: GridwalkSettings, n_units: int, factorised: bool) -> dict[str, Any]:
    """The static keyword arguments of :func:`_chains` for ``settings`` (as
    :func:`_resolved` gives them) on a grid of ``n_units`` units."""
    return {
        "proposal": settings.proposal,
        "n_units": n_units,
        "draws": int(settings.draws),
        "warmup": int(settings.warmup),
        "factorised": bool(factorised),
    }


def run_gridwalk(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float,
    alpha: float | Sequence[float] = 1.0,
    sampler: GridwalkSettings | None = None,
    seed: int = 0,
    mask: np.ndarray | None = None,
    modules: Sequence[str] | None = None,
    factorised: bool = False,
    pointwise: bool = True,
) -> xr.DataTree:
    """Sample the grid posterior of the module weights with Gridwalk (Algorithm 1).

    Parameters
    ----------
    F, actions : array_like, shapes (T, N, A) and (T,)
        Unit Q-values and observed actions (integers in ``[0, A)``).
    eta : float
        Fixed inverse temperature (Algorithm 1 treats it as known).
    alpha : float or sequence of float, default 1.0
        Dirichlet concentration of the grid prior (see the module docstring).
    sampler : GridwalkSettings
        Grid step, proposal, draws, burn-in, chains, tabulation (:class:`GridwalkSettings`).
    seed : int
        Seed of the PRNG key.
    mask : array_like of bool, shape (T,), optional
        ``False`` for padding steps.
    modules : sequence of str, optional
        Module names.
    factorised : bool, default False
        Use the paper's factorised likelihood (Eq. 14), as the paper did. The
        ``log_likelihood`` group then holds Eq. 14's per-step factors, which are not
        normalised over actions.
    pointwise : bool, default True
        Attach the pointwise log-likelihood and posterior-predictive actions.

    Returns
    -------
    xarray.DataTree
        As :func:`~bayes_modirl.inference.nuts.run_nuts`; ``sample_stats`` holds
        ``acceptance_rate`` and ``lp`` (log posterior up to a constant).
    """
    F, actions, mask = check_data(F, actions, mask)
    n_modules = F.shape[1]
    modules = check_modules(modules, n_modules)
    alpha_vec = check_alpha(alpha, n_modules)
    eta = _require_eta(eta)
    settings, n_units = _resolved(sampler, n_modules)
    table = None
    if settings.cache:
        counts = grid_counts(n_modules, settings.delta)
        log_post = _log_posterior_table(counts, F, actions, mask, eta, alpha_vec, factorised)
        table = jnp.asarray(log_post)

    key_predict = jax.random.split(jax.random.key(seed))[1]
    positions, lp, acceptance = _run_chains(
        _chain_keys(seed, settings.chains),
        table,
        jnp.asarray(F),
        jnp.asarray(actions),
        jnp.asarray(mask),
        jnp.asarray(eta),
        jnp.asarray(alpha_vec),
        **_chain_options(settings, n_units, factorised),
    )
    attrs = fit_attrs(
        "gridwalk",
        modules,
        alpha=alpha_vec,
        eta=eta,
        grid_prior="dirichlet-multinomial",
        seed=seed,
        factorised=factorised,
        **dataclasses.asdict(settings),
    )
    return build_datatree(
        posterior={"w": np.asarray(positions) / n_units},
        sample_stats={"lp": np.asarray(lp), "acceptance_rate": np.asarray(acceptance)},
        F=F,
        actions=actions,
        mask=mask,
        modules=modules,
        model=ModelOptions(eta=eta, alpha=alpha_vec, factorised=bool(factorised)),
        key=key_predict,
        attrs=attrs,
        pointwise=pointwise,
    )


# --------------------------------------------------------------------------- many data sets


@partial(jax.jit, static_argnames=(*_CHAIN_STATIC, "chains"))
def _summarise_chunk(
    seeds: jax.Array,
    tables: jax.Array | None,
    F: jax.Array,
    actions: jax.Array,
    mask: jax.Array,
    eta: jax.Array,
    alpha: jax.Array,
    *,
    chains: int,
    **static: object,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Posterior mean (B, N), sd (B, N) and mean acceptance (B,) of a chunk of data sets."""

    def one(seed: jax.Array, table: jax.Array | None, F: jax.Array, actions, mask):
        positions, _, acceptance = _chains(
            _chain_keys(seed, chains), table, F, actions, mask, eta, alpha, **static
        )
        w = positions.reshape(-1, positions.shape[-1]).astype(jnp.float32) / static["n_units"]
        return jnp.mean(w, axis=0), jnp.std(w, axis=0), jnp.mean(acceptance)

    return jax.vmap(one)(seeds, tables, F, actions, mask)


def run_gridwalk_batch(
    F: np.ndarray,
    actions: np.ndarray,
    *,
    eta: float,
    alpha: float | Sequence[float] = 1.0,
    sampler: GridwalkSettings | None = None,
    seed: int | Sequence[int] = 0,
    mask: np.ndarray | None = None,
    factorised: bool = False,
    chunk: int = 256,
    progress: bool | None = None,
) -> BatchEstimate:
    """:func:`run_gridwalk` on B data sets at once, summarised by posterior means.

    One compiled program runs every chain of a chunk of data sets (:func:`jax.vmap` over
    data sets and chains). Data set ``b`` with seed ``seeds[b]`` gets exactly the chains of
    ``run_gridwalk(F[b], actions[b], seed=seeds[b], ...)`` (the same keys, start points and
    grid table), up to float32 round-off in the tabulated log-likelihood; only the summaries
    are returned, not the draws.

    Parameters
    ----------
    F, actions : array_like, shapes (B, T, N, A) and (B, T)
        Unit Q-values and observed actions of every data set (as
        :func:`~bayes_modirl.inference.batch.check_batch` takes them).
    eta, alpha, sampler, factorised
        As for :func:`run_gridwalk` (the same for every data set; ``cache`` is decided
        once for the batch by the same rule).
    mask : array_like of bool, shape (B, T), optional
        ``False`` for padding steps.
    seed : int or sequence of int
        One seed per data set, or a first seed ``s`` (data set ``b`` gets ``s + b``).
    chunk : int, default 256
        Data sets per compiled call.
    progress : bool, optional
        As for :func:`~bayes_modirl.inference.batch.map_chunks`.

    Returns
    -------
    BatchEstimate
        ``w`` (B, N) posterior means and ``w_sd`` (B, N) posterior sds over all kept draws;
        ``details`` holds ``acceptance_rate`` (B,), the mean acceptance probability.
    """
    start = time.perf_counter()
    F, actions, mask = check_batch(F, actions, mask)
    n_data, _, n_modules, _ = F.shape
    alpha_vec = check_alpha(alpha, n_modules)
    eta = _require_eta(eta)
    settings, n_units = _resolved(sampler, n_modules)
    cache = settings.cache
    seeds = batch_seeds(seed, n_data)
    static = {**_chain_options(settings, n_units, factorised), "chains": int(settings.chains)}
    consts = (jnp.asarray(eta), jnp.asarray(alpha_vec))

    if cache:
        counts = grid_counts(n_modules, settings.delta)
        log_prior = grid_log_prior(counts, alpha_vec)

    def run(s_c: np.ndarray, F_c: np.ndarray, a_c: np.ndarray, m_c: np.ndarray):
        tables = None
        if cache:  # as _log_posterior_table: float64 sum, then the chains' float type
            per_set = partial(_log_likelihood_table, factorised=bool(factorised))
            ll = jax.vmap(per_set, in_axes=(None, 0, 0, 0, None))(  # (B, G)
                jnp.asarray(counts / n_units),
                jnp.asarray(F_c),
                a_c,
                m_c,
                consts[0],
            )
            tables = jnp.asarray(np.asarray(ll, np.float64) + log_prior)
        return _summarise_chunk(
            jnp.asarray(s_c), tables, jnp.asarray(F_c), a_c, m_c, *consts, **static
        )

    mean, sd, acceptance = map_chunks(
        run,
        (seeds, F, actions, mask),
        chunk=chunk,
        progress=progress,
        desc="Gridwalk fits",
    )
    return BatchEstimate(
        method="gridwalk",
        w=mean.astype(np.float64),
        eta=np.full(n_data, eta),
        converged=np.ones(n_data, bool),
        seconds=time.perf_counter() - start,
        w_sd=sd.astype(np.float64),
        details={"acceptance_rate": acceptance.astype(np.float64)},
    )
