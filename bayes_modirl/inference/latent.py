r"""The likelihood of a sparse recording, summed over the decisions between its samples.

Between samples ``j`` and ``j + 1`` the walker decides ``n_j`` times unseen. With its heading
at sample ``j`` on a lattice (window index ``m``), the candidate sequences ``r`` (of
:class:`~bayes_modirl.inference.candidates.Candidates`, which the world layer's
``candidate_sequences`` walks) give a transition matrix over the headings,

.. math::

    T_j[m, m'] = \sum_{r: m \to m'} \prod_i \pi(a_{ri} \mid s_{ri})
                 \; \mathcal N\big(u_r;\ 0,\ \sigma_\parallel^2\big)
                 \; \mathcal N\big(v_r;\ 0,\ \sigma_\perp^2\big),

with ``π`` the model's softmax policy (η Σₙ wₙ Q₁⁽ⁿ⁾ + b), ``u_r`` and ``v_r`` the
components of the sequence's end minus the next sample along the path and across it, and
``σ = (σ_∥, σ_⊥)`` the spread of the recorded position about the walker's along and across
the path (a head's gait sway is lateral; noise and the steps' timing are in both). A scalar
``σ`` is isotropic. The forward
algorithm then gives ``log p(y | w, η, b, σ) = Σ_j log Σ_{m'} α_{j+1}[m']`` with ``α``
normalised at every sample and started uniform at each trial's first interval (and after a
gap). The decisions' states are collapsed to distinct rows, as for encoded steps.

:func:`latent_model` puts the package's priors on it (Dirichlet weights, ``η ~ LogNormal``
of :data:`~bayes_modirl.inference.model.ETA_PRIOR`, optionally the zero-sum action bias) and
``σ ~ LogNormal(log 2 cm, 1)``; :func:`fit_latent_map` maximises the likelihood,
:func:`laplace_draws` draws from the Laplace approximation at its maximum, and
:func:`sample_latent` runs NUTS. Each takes
:class:`~bayes_modirl.inference.tracking.TrackingArrays` as well (the body and the gait
hidden): they call the arrays' ``log_likelihood``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

from bayes_modirl.errors import FitError
from bayes_modirl.inference.candidates import MAX_DECISIONS, Candidates
from bayes_modirl.inference.model import ACTION_BIAS_SCALE, ETA_PRIOR
from bayes_modirl.inference.nuts_core import NutsSettings, chain_keys, chains_program, progress_bar
from bayes_modirl.inference.optimise import FLOAT32_FTOL, StuckSearch, lbfgs

__all__ = [
    "SIGMA_PRIOR",
    "LatentArrays",
    "device_arrays",
    "fit_bias_only",
    "fit_latent_map",
    "laplace_draws",
    "latent_arrays",
    "latent_log_likelihood",
    "latent_model",
    "likelihood_objective",
    "log_likelihood_at",
    "padded",
    "padded_sizes",
    "sample_latent",
    "sequence_log_policy",
    "sway_log_likelihood",
    "sway_on_grid",
    "sway_value_and_grad",
    "weighted_trials",
]

SIGMA_PRIOR: tuple[float, float] = (math.log(0.02), 1.0)
"""``(loc, scale)`` of the LogNormal prior on the emission's ``sigma`` (m)."""


@partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        *("F", "code", "actions", "mask", "end_offset", "end_normal"),
        *("row_interval", "segment", "restart", "interval_trial", "weight"),
    ],
    meta_fields=["window"],
)
@dataclass(frozen=True)
class LatentArrays:
    """The candidates of one or more trials, ready for the likelihood.

    A JAX pytree: compiled functions take it as an argument (its arrays are not baked into
    the compiled code as constants).

    Attributes
    ----------
    F
        Unit Q-values of the distinct decision states, shape (U, N, A).
    code
        Row of ``F`` of each decision, shape (R, K, S) int: with K > 1, the decisions'
        states at K positions of the sequence's start (the body's uncertainty; a
        sequence's policy term is the mean over them, :func:`sequence_log_policy`).
    actions
        Shape (R, S) int.
    mask
        Shape (R, S) float (1 for a real decision).
    end_offset
        Each sequence's end minus the next sample, shape (R, 2) (m).
    end_normal
        Unit normal of the path at that sample, shape (R, 2).
    row_interval
        The interval of each sequence, shape (R,) int.
    segment
        ``(interval · W + start) · W + end`` of each sequence, shape (R,) int.
    restart
        Shape (J,) bool.
    interval_trial
        The trial of each interval, shape (J,) int (−1 for the padding): the candidate set
        given, or in the filter's arrays the trial of that set (its ``trial_group``).
    weight
        Each interval's weight in the log likelihood, shape (J,) float: 1, or 0 for the
        trials held out of a fit (:func:`weighted_trials`; 0 for the padding).
    window
        W (static: compiled functions specialise on it). The trials' step counts are not
        among the fields, so that the profiles over counts share compiled programs.
    """

    F: np.ndarray
    code: np.ndarray
    actions: np.ndarray
    mask: np.ndarray
    end_offset: np.ndarray
    end_normal: np.ndarray
    row_interval: np.ndarray
    segment: np.ndarray
    restart: np.ndarray
    interval_trial: np.ndarray
    weight: np.ndarray
    window: int

    @property
    def n_intervals(self) -> int:
        """Number of intervals J."""
        return len(self.restart)

    def log_likelihood(
        self, w: jax.Array, eta: jax.Array, bias: jax.Array | None, sigma: jax.Array
    ) -> jax.Array:
        """:func:`latent_log_likelihood`; the compiled functions below call this method, so
        that they take :class:`~bayes_modirl.inference.tracking.TrackingArrays` as well."""
        return latent_log_likelihood(self, w, eta, bias, sigma)


def distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(rows, axis=0, return_inverse=True)`` for rows of small integers (the
    modules' states), through one integer per row (the columns in mixed radix): the same
    rows in the same order, without sorting the rows.

    Parameters
    ----------
    rows : numpy.ndarray of int, shape (M, N)

    Returns
    -------
    distinct : numpy.ndarray, shape (U, N)
        The distinct rows in lexicographic order.
    inverse : numpy.ndarray of int, shape (M,)
        Each row's index in ``distinct``.
    """
    rows = np.asarray(rows)
    if rows.size == 0:
        return np.unique(rows, axis=0, return_inverse=True)
    lo = rows.min(axis=0)
    span = rows.max(axis=0).astype(np.int64) - lo + 1
    total = float(np.prod(span.astype(float)))
    if total > 2.0**62:  # no integer key: sort the rows
        return np.unique(rows, axis=0, return_inverse=True)
    radix = np.concatenate([np.cumprod(span[::-1])[::-1][1:], [1]]).astype(np.int64)
    key = (rows - lo).astype(np.int64) @ radix
    if total <= 8 * len(rows) + 2**20:  # a table of every key
        present = np.zeros(int(total), bool)
        present[key] = True
        keys = np.flatnonzero(present)
        inverse = (np.cumsum(present) - 1)[key]
    else:
        keys, inverse = np.unique(key, return_inverse=True)
    distinct = (keys[:, None] // radix) % span + lo
    return distinct.astype(rows.dtype), inverse


def latent_arrays(candidates: list[Candidates], features: Any) -> LatentArrays:
    """Stack trials' candidates and collapse their decision states.

    Parameters
    ----------
    candidates
        One per trial, all with the same window.
    features
        ``states (P, N) -> unit Q-values (P, N, A)``, e.g.
        the ``features`` method of the world layer's ``QTables``.

    Returns
    -------
    LatentArrays
    """
    W = candidates[0].window
    S = max(c.actions.shape[1] for c in candidates)
    K = max(c.states.shape[1] if c.states.ndim == 4 else 1 for c in candidates)
    base = 0
    segs, restarts, states, actions, masks, normals = [], [], [], [], [], []
    offsets, rows = [], []
    for c in candidates:
        pad = ((0, 0), (0, S - c.actions.shape[1]))
        st = c.states if c.states.ndim == 4 else c.states[:, None]
        st = np.broadcast_to(st, (len(st), K, *st.shape[2:]))  # (R, K, S_c, N)
        states.append(np.pad(st, ((0, 0), (0, 0), pad[1], (0, 0))))
        actions.append(np.pad(c.actions, pad))
        masks.append(np.pad(c.mask, pad))
        normals.append(c.normal[c.interval + 1])
        offsets.append(c.end_offset)
        rows.append(base + c.interval)
        segs.append(((base + c.interval) * W + c.start) * W + c.end)
        restarts.append(c.restart)
        base += c.n_intervals
    states_all = np.concatenate(states).transpose(0, 2, 1, 3)  # (R, S, K, N)
    mask = np.concatenate(masks)
    distinct, inverse = distinct_rows(states_all[mask].reshape(-1, states_all.shape[-1]))
    code = np.zeros((*mask.shape, K), int)
    code[mask] = inverse.reshape(-1, K)
    code = code.transpose(0, 2, 1)  # (R, K, S)
    return LatentArrays(
        F=np.asarray(features(distinct), np.float32),
        code=code,
        actions=np.concatenate(actions),
        mask=mask.astype(np.float32),
        end_offset=np.concatenate(offsets).astype(np.float32),
        end_normal=np.concatenate(normals).astype(np.float32),
        row_interval=np.concatenate(rows),
        segment=np.concatenate(segs),
        restart=np.concatenate(restarts),
        interval_trial=np.repeat(np.arange(len(candidates)), [c.n_intervals for c in candidates]),
        weight=np.ones(base, np.float32),
        window=W,
    )


def padded_sizes(R: int, U: int, min_rows: int, min_states: int) -> tuple[int, int]:
    """The padded counts of sequences (two sizes per doubling, at least ``min_rows``) and of
    distinct states (a power of two of at least an eighth of the sequences', and of
    ``min_states``: a size set by the sequences' alone wherever it holds ``U``)."""
    from bayes_modirl.inference.sufficient import bucket_size

    Rp = bucket_size(R, min_rows, 2)
    return Rp, bucket_size(max(U, Rp // 8), min_states, 1)


def padded(arrays: LatentArrays) -> LatentArrays:
    """``arrays`` padded to a few shapes, so that the likelihood's compiled programs serve
    the many candidate sets of one fit's profiles, and of other walkers and fits: its
    sequences to two sizes per doubling, its distinct states to a power of two of at least
    an eighth of that (states cost little next to sequences, and so the shape is mostly
    the sequences' alone), its
    intervals by :func:`~bayes_modirl.inference.sufficient.bucket_size`, every sequence to
    :data:`~bayes_modirl.inference.candidates.MAX_DECISIONS` decisions.

    The padding changes no likelihood: padded sequences fall in the one segment after the
    intervals' (``segment`` = J · W · W), which the likelihood drops, padded decisions are
    masked out, and padded intervals have no sequence and restart the chain, adding
    nothing (see :func:`latent_log_likelihood`).
    """
    from bayes_modirl.inference.sufficient import bucket_size

    R, U, J, W = len(arrays.actions), len(arrays.F), arrays.n_intervals, arrays.window
    (Rp, Up), Jp = padded_sizes(R, U, 1024, 256), bucket_size(J, 64)
    S = MAX_DECISIONS - arrays.actions.shape[1]  # decisions per sequence, padded to the most

    def rows(a: np.ndarray, value: float = 0, decisions: bool = False) -> np.ndarray:
        widths = [(0, Rp - R)] + [(0, 0)] * (a.ndim - 1)
        if decisions:
            widths[-1] = (0, S)
        return np.pad(a, widths, constant_values=value)

    return LatentArrays(
        F=np.pad(arrays.F, ((0, Up - U), (0, 0), (0, 0))),
        code=rows(arrays.code, decisions=True),
        actions=rows(arrays.actions, decisions=True),
        mask=rows(arrays.mask, decisions=True),
        end_offset=rows(arrays.end_offset),
        end_normal=rows(arrays.end_normal),
        row_interval=rows(arrays.row_interval),
        segment=rows(arrays.segment, Jp * W * W),
        restart=np.pad(arrays.restart, (0, Jp - J), constant_values=True),
        interval_trial=np.pad(arrays.interval_trial, (0, Jp - J), constant_values=-1),
        weight=np.pad(arrays.weight, (0, Jp - J)),
        window=W,
    )


def weighted_trials[ArraysT](arrays: ArraysT, weights: np.ndarray) -> ArraysT:
    """``arrays`` with each trial's intervals weighted by ``weights`` in the log likelihood.

    Weight 0 holds a trial out of a fit, and weight 1 for it alone scores it: the same
    shapes as the whole walker's, so that the folds of a cross-validation reuse its compiled
    programs instead of compiling one set per fold.

    Parameters
    ----------
    arrays
        A :class:`LatentArrays`, or an object holding one as ``latent`` (the filter's
        :class:`~bayes_modirl.inference.tracking.TrackingArrays`).
    weights
        One per trial given to :func:`latent_arrays`, shape (T,).
    """
    lat = getattr(arrays, "latent", arrays)
    weights = np.append(np.asarray(weights, np.float32), np.float32(0))  # [-1]: the padding
    lat = replace(lat, weight=weights[lat.interval_trial])
    return replace(arrays, latent=lat) if hasattr(arrays, "latent") else lat


def sequence_log_policy(
    logp: jax.Array, code: jax.Array, actions: jax.Array, mask: jax.Array
) -> jax.Array:
    """Each sequence's log probability under the policy, its decisions' states averaged.

    Parameters
    ----------
    logp
        Log policy of each distinct state, shape (U, A).
    code, actions, mask
        As in :class:`LatentArrays`: shapes (R, K, S), (R, S), (R, S).

    Returns
    -------
    jax.Array
        ``log (1/K) Σ_k Π_s π(a_s | state_{k,s})``, shape (R,).
    """
    code, actions, mask = jnp.asarray(code), jnp.asarray(actions), jnp.asarray(mask)
    node = (logp[code, actions[:, None, :]] * mask[:, None, :]).sum(axis=-1)  # (R, K)
    return jax.nn.logsumexp(node, axis=1) - jnp.log(node.shape[1])


def latent_log_likelihood(
    arrays: LatentArrays,
    w: jax.Array,
    eta: jax.Array,
    bias: jax.Array | None,
    sigma: jax.Array,
    *,
    shift: jax.Array | None = None,
) -> jax.Array:
    """``log p(samples | w, η, b, σ)`` by the forward algorithm (see the module docstring).

    Parameters
    ----------
    arrays
        From :func:`latent_arrays`.
    w
        Module weights, shape (N,).
    eta
        Inverse temperature, shape ().
    bias
        Action bias, shape (A,), or ``None``.
    sigma
        Emission spread (m): shape () (isotropic) or (2,) (along and across the path).
    shift
        Shape (J, 2): a displacement added to every interval's sequence ends (m), e.g.
        the change of the gait sway from one sample to the next; ``None``: none.

    Returns
    -------
    jax.Array
        Shape ().
    """
    W, J = arrays.window, arrays.n_intervals
    F = jnp.asarray(arrays.F)
    logits = eta * jnp.einsum("una,n->ua", F, w)
    if bias is not None:
        logits = logits + bias
    logp = jax.nn.log_softmax(logits, axis=-1)  # (U, A)
    policy = sequence_log_policy(logp, arrays.code, arrays.actions, arrays.mask)
    e = jnp.asarray(arrays.end_offset)
    if shift is not None:
        e = e + shift[jnp.asarray(arrays.row_interval)]
    n = jnp.asarray(arrays.end_normal)
    across = jnp.sum(e * n, axis=-1)
    along = e[:, 0] * n[:, 1] - e[:, 1] * n[:, 0]
    s_along, s_across = jnp.broadcast_to(jnp.asarray(sigma), (2,))
    emission = (
        -(along**2) / (2 * s_along**2)
        - across**2 / (2 * s_across**2)
        - jnp.log(2 * jnp.pi * s_along * s_across)
    )
    v = policy + emission
    seg = jnp.asarray(arrays.segment)
    n_seg = J * W * W
    # one segment more than the intervals have: padded sequences (:func:`padded`) fall in
    # it and are dropped with it, in range, so that no index is out of bounds
    top = jax.ops.segment_max(v, seg, n_seg + 1)
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    total = jax.ops.segment_sum(jnp.exp(v - top[seg]), seg, n_seg + 1)
    log_t = jnp.where(total > 0, jnp.log(jnp.maximum(total, 1e-30)) + top, -1e30)
    log_t = log_t[:n_seg].reshape(J, W, W)
    uniform = jnp.full(W, -jnp.log(W))

    def step(alpha: jax.Array, x: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        t_j, restart = x
        alpha = jnp.where(restart, uniform, alpha)
        new = jax.nn.logsumexp(alpha[:, None] + t_j, axis=0)
        norm = jax.nn.logsumexp(new)
        reached = norm > -1e29
        return jnp.where(reached, new - norm, uniform), jnp.where(reached, norm, 0.0)

    _, norms = jax.lax.scan(step, uniform, (log_t, jnp.asarray(arrays.restart)))
    return jnp.sum(norms * jnp.asarray(arrays.weight))


def latent_model(
    arrays: LatentArrays,
    alpha: np.ndarray,
    *,
    bias_scale: float | None = ACTION_BIAS_SCALE,
    eta_prior: tuple[float, float] = ETA_PRIOR,
    sigma: float | tuple[float, float] | None = None,
    sigma_prior: tuple[float, float] = SIGMA_PRIOR,
) -> None:
    """NumPyro model: the package's priors with :func:`latent_log_likelihood`.

    Parameters
    ----------
    arrays
        From :func:`latent_arrays`.
    alpha
        Dirichlet concentration, shape (N,).
    bias_scale
        Scale of the zero-sum action bias's prior; ``None``: no bias.
    sigma
        A fixed emission spread (m), isotropic or ``(along, across)`` the path; ``None``: an
        isotropic one inferred, with ``sigma_prior``.
    eta_prior, sigma_prior
        ``(loc, scale)`` of the LogNormal priors on η and σ.
    """
    w = numpyro.sample("w", dist.Dirichlet(jnp.asarray(alpha, jnp.float32)))
    eta = numpyro.sample("eta", dist.LogNormal(*eta_prior))
    bias = None
    if bias_scale is not None:
        A = arrays.F.shape[-1]
        bias = numpyro.sample("action_bias", dist.ZeroSumNormal(bias_scale, event_shape=(A,)))
    if sigma is None:
        sigma = numpyro.sample("sigma", dist.LogNormal(*sigma_prior))
    numpyro.factor("log_likelihood", arrays.log_likelihood(w, eta, bias, sigma))


def _unpack(
    x: jax.Array, N: int, A: int, bias: bool, sigma: float | tuple[float, float] | None
) -> tuple[jax.Array, ...]:
    w = jax.nn.softmax(jnp.concatenate([x[: N - 1], jnp.zeros(1)]))
    eta = jnp.exp(x[N - 1])
    k = N
    if sigma is None:
        sigma, k = jnp.exp(x[N]), N + 1
    b = None
    if bias:
        free = x[k:]
        b = jnp.concatenate([free, -free.sum(keepdims=True)])
    return w, eta, b, sigma


def _noise(sigma: float | tuple[float, float] | list[float] | None) -> jax.Array | None:
    """A fixed noise as a traced argument of the compiled functions, shape () or (2,)
    (isotropic, or along and across the path), so that a new value does not compile them
    again; ``None`` (inferred) stays ``None``."""
    return None if sigma is None else jnp.asarray(sigma, jnp.float32)


def device_arrays(arrays: Any) -> Any:
    """``arrays`` (:class:`LatentArrays`, :class:`~bayes_modirl.inference.tracking.TrackingArrays`
    or any tuple of arrays) with its arrays on the device, to be passed to compiled
    functions. ``jax.device_put``, not ``jnp.asarray``, which compiles a copy for every
    new shape."""
    return jax.device_put(arrays)


def _log_prior(
    x: jax.Array,
    N: int,
    bias: bool,
    sigma: float | tuple[float, ...] | None,
    alpha: jax.Array,
) -> jax.Array:
    """The log density of :func:`latent_model`'s priors in the unconstrained coordinates
    of :func:`fit_latent_map`, with their Jacobians: ``Σ αₙ log wₙ`` (a Dirichlet times the
    softmax's Jacobian ``Π wₙ``), normals on ``log η`` and ``log σ`` (the LogNormal
    priors), and the zero-sum bias's ``−‖b‖² / 2 s²``; up to a constant."""
    log_w = jax.nn.log_softmax(jnp.concatenate([x[: N - 1], jnp.zeros(1)]))
    lp = jnp.sum(alpha * log_w)
    lp += dist.Normal(*ETA_PRIOR).log_prob(x[N - 1])
    k = N
    if sigma is None:
        lp += dist.Normal(*SIGMA_PRIOR).log_prob(x[N])
        k = N + 1
    if bias:
        free = x[k:]
        b = jnp.concatenate([free, -free.sum(keepdims=True)])
        lp += -0.5 * jnp.sum(b**2) / ACTION_BIAS_SCALE**2
    return lp


def _negative(
    x: jax.Array,
    arrays: LatentArrays,
    bias: bool,
    sigma: float | tuple[float, ...] | None,
    alpha: jax.Array | None = None,
) -> jax.Array:
    """The negative log likelihood at ``x``, or with ``alpha`` the negative log posterior
    density in those coordinates (:func:`_log_prior`)."""
    N, A = arrays.F.shape[1:]
    value = -arrays.log_likelihood(*_unpack(x, N, A, bias, sigma))
    return value if alpha is None else value - _log_prior(x, N, bias, sigma, alpha)


_negative_value_and_grad = jax.jit(jax.value_and_grad(_negative), static_argnames=("bias",))
_hessian = jax.jit(jax.hessian(_negative), static_argnames=("bias",))


def likelihood_objective(
    arrays: LatentArrays,
    *,
    bias: bool,
    sigma: float | tuple[float, float] | None,
    alpha: np.ndarray | None = None,
) -> tuple[Callable[[np.ndarray], tuple[float, np.ndarray]], Callable[[np.ndarray], np.ndarray]]:
    """The negative log likelihood in the coordinates of :func:`fit_latent_map` (the
    weights' log-ratios to the last, ``log η``, ``log σ`` when inferred, the bias's first
    A − 1 components), as compiled functions of those coordinates ``x`` (K,); with
    ``alpha`` (N,), the negative log posterior density there (:func:`_log_prior`).

    Returns
    -------
    value_and_grad
        ``x -> (value, gradient (K,))``, for :func:`~bayes_modirl.inference.optimise.lbfgs`.
    hessian
        ``x -> Hessian (K, K)``.
    """
    fixed = _noise(sigma)
    data = device_arrays(arrays)
    prior = None if alpha is None else jnp.asarray(alpha, jnp.float32)

    def value_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
        v, g = _negative_value_and_grad(jnp.asarray(x, jnp.float32), data, bias, fixed, prior)
        return float(v), np.asarray(g, float)

    def hessian(x: np.ndarray) -> np.ndarray:
        return np.asarray(_hessian(jnp.asarray(x, jnp.float32), data, bias, fixed, prior), float)

    return value_and_grad, hessian


@jax.jit
def _log_likelihood_at(
    arrays: LatentArrays,
    w: jax.Array,
    eta: jax.Array,
    bias: jax.Array | None,
    sigma: jax.Array,
) -> jax.Array:
    return arrays.log_likelihood(w, eta, bias, sigma)


def log_likelihood_at(
    arrays: LatentArrays,
    w: np.ndarray,
    eta: float,
    bias: np.ndarray | None,
    sigma: float | tuple[float, float] | list[float],
) -> float:
    """:func:`latent_log_likelihood` at one point, compiled (``arrays`` as an argument)."""
    b = None if bias is None else jnp.asarray(bias, jnp.float32)
    w = jnp.asarray(w, jnp.float32)
    data = device_arrays(arrays)
    return float(_log_likelihood_at(data, w, jnp.float32(eta), b, _noise(sigma)))


def sway_log_likelihood(
    x: jax.Array,
    arrays: LatentArrays,
    times: jax.Array,
    normal: jax.Array,
    w: jax.Array,
    eta: jax.Array,
    bias: jax.Array | None,
    sigma: float,
) -> jax.Array:
    """:func:`latent_log_likelihood` of one trial with a gait sway taken off its samples.

    The sway ``s(t) = x₀ sin 2πx₂t + x₁ cos 2πx₂t`` moves the sample at ``t`` by ``s(t)``
    along the path's normal, and so every interval's end relative to its start by
    ``s(t_{j+1}) n_{j+1} − s(t_j) n_j``.

    Parameters
    ----------
    x
        ``(a, b, f)``: the sine and cosine amplitudes (m) and the frequency (Hz), shape (3,).
    arrays
        One trial's, from :func:`latent_arrays`.
    times, normal
        The trial's sample times (s), shape (J + 1,), and path normals, shape (J + 1, 2).
    w, eta, bias, sigma
        As for :func:`latent_log_likelihood` (``sigma`` isotropic).
    """
    phase = 2 * jnp.pi * x[2] * times
    at = (x[0] * jnp.sin(phase) + x[1] * jnp.cos(phase))[:, None] * normal
    return latent_log_likelihood(arrays, w, eta, bias, sigma, shift=at[1:] - at[:-1])


@partial(jax.jit, static_argnames=("sigma",))
def sway_on_grid(xs: jax.Array, *args: Any, sigma: float) -> jax.Array:
    """:func:`sway_log_likelihood` at every row of ``xs`` (B, 3), compiled; ``args`` are
    its ``arrays, times, normal, w, eta, bias``. Returns shape (B,)."""
    return jax.vmap(lambda x: sway_log_likelihood(x, *args, sigma))(xs)


@partial(jax.jit, static_argnames=("sigma",))
def sway_value_and_grad(x: jax.Array, *args: Any, sigma: float) -> tuple[jax.Array, jax.Array]:
    """The negative :func:`sway_log_likelihood` and its gradient in ``x``, compiled."""
    return jax.value_and_grad(lambda x: -sway_log_likelihood(x, *args, sigma))(x)


def fit_latent_map(
    arrays: LatentArrays,
    *,
    bias: bool = False,
    sigma: float | tuple[float, float] | None = None,
    start: dict[str, np.ndarray] | None = None,
    alpha: np.ndarray | None = None,
    ftol: float = FLOAT32_FTOL,
) -> dict[str, np.ndarray]:
    """Maximum-likelihood ``w``, ``η``, ``σ`` (and the bias) by L-BFGS; with ``alpha``,
    the posterior mode in the unconstrained coordinates instead.

    Parameters
    ----------
    arrays
        From :func:`latent_arrays`.
    bias
        Whether to fit an action bias.
    sigma
        A fixed emission spread (m), isotropic or ``(along, across)`` the path; ``None``: an
        isotropic one estimated too.
    start
        A previous estimate to start from (keys ``w``, ``eta``, ``sigma``).
    alpha
        The Dirichlet concentration of the weights' prior, shape (N,): maximise the
        posterior density of :func:`latent_model` in the coordinates the optimiser moves
        in (the weights' log-ratios to the last, ``log η``, ``log σ``, the bias), priors
        and Jacobians included. Unlike the maximum of the likelihood it lies inside the
        simplex, where a weight with no evidence for it sits on the boundary.
    ftol
        The search's stopping rule (:func:`~bayes_modirl.inference.optimise.lbfgs`):
        float32's resolution of the value by default; SciPy's own
        (:data:`~bayes_modirl.inference.optimise.FLOAT64_FTOL`) goes on to where a
        Laplace approximation's Hessian is taken.

    Returns
    -------
    dict
        ``w`` (N,), ``eta``, ``sigma`` (a float, or a list of two), ``action_bias`` (A,) or
        ``None``, ``log_likelihood`` (at the estimate), ``x`` (the unconstrained
        coordinates), ``alpha`` (as given).
    """
    N, A = arrays.F.shape[1:]
    free_sigma = sigma is None
    x0 = np.zeros(N + free_sigma + (A - 1 if bias else 0))
    x0[N - 1] = math.log(10.0)
    if free_sigma:
        x0[N] = math.log(0.02)
    if start is not None:
        lw = np.log(np.maximum(np.asarray(start["w"], float), 1e-6))
        x0[: N - 1] = lw[:-1] - lw[-1]
        x0[N - 1] = math.log(float(start["eta"]))
        if free_sigma:
            x0[N] = float(np.mean(np.log(start["sigma"])))

    objective, _ = likelihood_objective(arrays, bias=bias, sigma=sigma, alpha=alpha)
    try:
        res = lbfgs(objective, x0, ftol=ftol, must_move=True)
    except StuckSearch as e:
        if e.value != 0.0:
            raise
        # a likelihood of exactly 0: no interval reached by any sequence (each adds 0)
        raise FitError(
            "no interval between the samples is reached by a sequence of the world's "
            f"actions where the search went ({e}): the step count may not fit the "
            "recording, or the turns may not reach its heading changes; give the counts "
            "when known (n_steps=), record longer trials, or widen the turns"
        ) from None
    x = jnp.asarray(res.x, jnp.float32)
    w, eta, b, sigma = _unpack(x, N, A, bias, sigma)
    ll = -float(res.fun)
    if alpha is not None:  # the likelihood alone at the posterior mode
        ll = -likelihood_objective(arrays, bias=bias, sigma=sigma)[0](res.x)[0]
    return {
        "w": np.asarray(w, float),
        "eta": float(eta),
        "sigma": float(sigma) if np.ndim(sigma) == 0 else [float(v) for v in sigma],
        "action_bias": None if b is None else np.asarray(b, float),
        "log_likelihood": ll,
        "x": np.asarray(res.x, float),
        "alpha": None if alpha is None else np.asarray(alpha, float),
    }


@jax.jit
def _bias_only_value_and_grad(
    free: jax.Array, arrays: LatentArrays, sigma: jax.Array
) -> tuple[jax.Array, jax.Array]:
    def negative(free: jax.Array) -> jax.Array:
        b = jnp.concatenate([free, -free.sum(keepdims=True)])
        w = jnp.full(arrays.F.shape[1], 1.0 / arrays.F.shape[1])
        return -arrays.log_likelihood(w, jnp.float32(0.0), b, sigma)

    return jax.value_and_grad(negative)(free)


def fit_bias_only(
    arrays: LatentArrays, sigma: float | tuple[float, float] | list[float]
) -> tuple[np.ndarray, float]:
    """The maximum-likelihood action bias with every module weight removed (η = 0), at a
    fixed noise: a person's own action preferences alone, the baseline the modules must beat.

    Returns
    -------
    tuple
        The bias (A,), zero-sum, and the log likelihood there.
    """
    A = arrays.F.shape[-1]
    data, fixed = device_arrays(arrays), _noise(sigma)

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        v, g = _bias_only_value_and_grad(jnp.asarray(x, jnp.float32), data, fixed)
        return float(v), np.asarray(g, float)

    res = lbfgs(objective, np.zeros(A - 1))
    free = np.asarray(res.x, float)
    return np.concatenate([free, [-free.sum()]]), -float(res.fun)


def laplace_draws(
    arrays: LatentArrays,
    est: dict[str, np.ndarray],
    *,
    bias: bool = False,
    sigma: float | tuple[float, float] | None = None,
    draws: int = 4000,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Draws from the Laplace approximation at an estimate of :func:`fit_latent_map`.

    A normal in the unconstrained coordinates of :func:`fit_latent_map` (the weights'
    log-ratios to the last, log η, log σ, the bias's first A − 1 components) with the
    inverse Hessian of the negative log likelihood at the maximum-likelihood estimate as
    its covariance: the posterior under a flat prior in those coordinates, to first order.
    At a posterior mode (``est`` fitted with ``alpha``) the Hessian is that of the negative
    log posterior density there, priors included.

    Parameters
    ----------
    arrays
        As for :func:`fit_latent_map`.
    est
        Its result (with ``x``, and ``alpha`` for a posterior mode).
    bias, sigma
        As for :func:`fit_latent_map`.
    draws, seed
        Number of draws and their seed.

    Returns
    -------
    dict
        ``w`` (D, N), ``eta`` (D,), ``sigma`` (D,) when inferred, ``action_bias`` (D, A)
        when fitted.

    Raises
    ------
    FitError
        If the Hessian is not positive definite (no maximum: a flat or non-convex
        direction, typically a weight on the simplex's boundary).
    """

    N, A = arrays.F.shape[1:]
    x = np.asarray(est["x"], float)
    alpha = est.get("alpha")
    H = likelihood_objective(arrays, bias=bias, sigma=sigma, alpha=alpha)[1](x)
    H = (H + H.T) / 2
    try:
        if not np.all(np.isfinite(H)) or np.linalg.eigvalsh(H).min() <= 0:
            raise np.linalg.LinAlgError
        chol = np.linalg.cholesky(np.linalg.inv(H))
        if not np.all(np.isfinite(chol)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        at = "maximum-likelihood estimate" if alpha is None else "posterior mode"
        raise FitError(
            f"the Hessian at the {at} is not positive definite (a flat or non-convex "
            "direction): no Laplace approximation there"
        ) from None
    z = np.random.default_rng(seed).standard_normal((draws, len(x)))
    xs = jnp.asarray(x + z @ chol.T, jnp.float32)
    w, eta, b, s = jax.vmap(lambda v: _unpack(v, N, A, bias, sigma))(xs)
    out = {"w": np.asarray(w, float), "eta": np.asarray(eta, float)}
    if sigma is None:
        out["sigma"] = np.asarray(s, float)
    if bias:
        out["action_bias"] = np.asarray(b, float)
    return out


def sample_latent(
    arrays: LatentArrays,
    alpha: np.ndarray,
    *,
    settings: NutsSettings | None = None,
    seed: int = 0,
    bias_scale: float | None = ACTION_BIAS_SCALE,
    sigma: float | tuple[float, float] | None = None,
    progress: bool = False,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """NUTS on :func:`latent_model`, the chains one after another.

    Parameters
    ----------
    arrays, alpha, bias_scale, sigma
        As for :func:`latent_model`.
    settings : NutsSettings, optional
        Warm-up, draws and chains (default: 500 + 500, 2 chains).
    seed : int
        Chain ``c`` starts from ``fold_in(key(seed), c)``.
    progress : bool
        A progress bar over every chain's iterations.

    Returns
    -------
    values : dict of numpy.ndarray
        Every site's draws, (C, D, ...).
    stats : dict of numpy.ndarray
        The sampler statistics (:data:`~bayes_modirl.inference.nuts_core.STATS`), (C, D).
    """
    s = settings or NutsSettings(warmup=500, draws=500, chains=2)
    model = partial(latent_model, bias_scale=bias_scale, sigma=sigma)
    program = jax.jit(chains_program(model, s, report=progress))
    with progress_bar(s, progress, "NUTS, sparse likelihood") as token:
        out = program(
            chain_keys(jax.random.key(seed), s.chains),
            token,
            None,
            None,
            jnp.arange(s.chains),
            arrays,
            jnp.asarray(alpha, jnp.float32),
        )
        values, stats = jax.tree.map(np.asarray, out)
    return values, stats
