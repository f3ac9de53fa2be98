r"""The likelihood of a sparse recording with the walker's body and its gait as hidden states.

:mod:`bayes_modirl.inference.latent` starts every interval between two samples at the
recorded sample. But a head tracker's sample is the body's position plus the head's lateral
gait sway plus noise, so that model must explain the sway of every sample twice, by the
decisions before it and after it, and it reads the sway as extra turns. Here the recorded
sample is a measurement of a hidden state instead,

.. math::

    y_j = p_j + g_j\, n_j + \varepsilon_j, \qquad \varepsilon_j \sim \mathcal N(0, \sigma^2 I),

with ``p_j`` the walker's body position, ``n_j`` the path's normal and ``g_j`` the sway, the
first component of an oscillator ``(g, h)`` that turns by ``2π f Δt`` from one sample to the
next (``f``: the walker's gait frequency). Between two samples the body moves by the
sequence's steps, ``p_{j+1} = p_j + d_r``, plus a small drift (:data:`DRIFT_M`), and the
oscillator drifts by :data:`SWAY_DRIFT_M`. Given the sequences, the model is linear and
Gaussian: a Kalman filter per hidden heading carries the mean and covariance of
``(p, g, h)``. At every sample the filter's components ending at one heading are merged
into one Gaussian by their moments (the generalised pseudo-Bayes filter of order one), and
the forward algorithm of :mod:`~bayes_modirl.inference.latent` sums over the headings with
each sequence's emission the filter's predictive density of the next sample.

At a trial's start the oscillator is ``N(0, a² I)`` with ``a`` = :data:`SWAY_PRIOR_M`, and
the body lies at the first sample minus the sway and the noise.

The candidate sequences may be walked from corrected samples ``ŷ`` (the body path
estimated by a first pass of this filter, :func:`filtered_body`): ``shift = y − ŷ`` at each
sample then enters the measurement, so that the likelihood stays that of the recorded
``y``, while the sequences kept and their module states follow the body.

A trial may bring several candidate sets, one per lattice offset (the heading lattice's
rotation, which the recording does not give): its likelihood is then their mean, the
offset summed over with a uniform prior instead of fixed at one value.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from bayes_modirl.inference.candidates import MAX_DECISIONS, Candidates
from bayes_modirl.inference.latent import (
    LatentArrays,
    device_arrays,
    latent_arrays,
    padded_sizes,
    sequence_log_policy,
)

__all__ = [
    "DRIFT_M",
    "ROW_CAP",
    "SWAY_DRIFT_M",
    "SWAY_PRIOR_M",
    "TrackingArrays",
    "filtered_body",
    "interval_terms",
    "set_log_likelihoods",
    "tracking_arrays",
    "tracking_log_likelihood",
]

#: Prior sd (m) of each component of the gait oscillator at a trial's start.
SWAY_PRIOR_M = 0.03

#: Drift (sd, m) of the body's position from one sample to the next, beyond the steps.
DRIFT_M = 0.002

#: Drift (sd, m) of each component of the gait oscillator from one sample to the next.
SWAY_DRIFT_M = 0.002

#: Most sequences kept per interval (the nearest to the next sample).
ROW_CAP = 512

_NEG = -1e30


def _bucket(n: int, size: int) -> int:
    return max(size, -(-n // size) * size)


def _interval_bucket(n: int) -> int:
    """Intervals padded to a multiple of 16 up to 64, then of 64: short trials scan few
    empty intervals, long ones share few compiled programs."""
    return _bucket(n, 16) if n <= 64 else _bucket(n, 64)


#: Sequences the filter takes at once: an interval's sequences (up to :data:`ROW_CAP`) are
#: split into blocks of this many, one scan step per block, so that the filter's work
#: follows the sequences there are rather than the interval with the most.
BLOCK = 128


def _blocks(rows: list[np.ndarray], Jp: int) -> dict[str, np.ndarray]:
    """Each interval's sequences (``rows[j]``, j < Jp; none beyond the list) in blocks of
    :data:`BLOCK` (at least one per interval), padded with blocks of the interval ``Jp``
    (an empty one) to one of two sizes per doubling (at least 64 blocks, so that the
    profiles' candidate sets share their compiled programs), as the fields of
    :class:`TrackingArrays`: ``rows`` (NB, BLOCK) int (−1 padded), ``block_interval``
    (NB,) and ``last_block`` (Jp,) the block that ends each interval."""
    parts, interval = [], []
    for j in range(Jp):
        r = rows[j] if j < len(rows) else np.zeros(0, int)
        n = max(1, -(-len(r) // BLOCK))
        block = np.full((n, BLOCK), -1)
        block.ravel()[: len(r)] = r
        parts.append(block)
        interval += [j] * n
    from bayes_modirl.inference.sufficient import bucket_size

    NB = len(interval)
    pad = bucket_size(NB, 64, 2) - NB
    real = np.array(interval)
    return {
        "rows": np.concatenate([*parts, np.full((pad, BLOCK), -1)]),
        "block_interval": np.concatenate([real, np.full(pad, Jp)]),
        "last_block": np.flatnonzero(np.append(real[1:] != real[:-1], True)),
    }


@partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        *("latent", "rows", "block_interval", "last_block"),
        *("normal_from", "normal_to", "dt"),
        *("shift_from", "shift", "frequency", "interval_trial", "trial_group"),
    ],
    meta_fields=[],
)
@dataclass(frozen=True)
class TrackingArrays:
    """The candidates of one or more trials, laid out per interval for the filter.

    A JAX pytree, like :class:`~bayes_modirl.inference.latent.LatentArrays`, whose
    compiled functions (maximum likelihood, profiles, NUTS) take it as well: its
    :meth:`log_likelihood` is :func:`tracking_log_likelihood`.

    Attributes
    ----------
    latent
        The sequences, their decisions' states and ends (rows, decisions and distinct
        states padded to a few sizes, so that profiles reuse their compiled programs).
    rows
        The sequences of each interval, nearest the next sample first (at most
        :data:`ROW_CAP`), in blocks of :data:`BLOCK` (at least one per interval, −1
        padded), shape (NB, BLOCK) int; NB is padded to one of two sizes per doubling with
        blocks of an empty interval J. J is padded to a multiple of 16 (of 64 beyond 64) with empty
        intervals that restart the chain (they add nothing to the likelihood).
    block_interval
        Each block's interval, shape (NB,) int, in order (an interval's blocks follow each
        other).
    last_block
        The last block of each interval, shape (J,) int.
    normal_from, normal_to
        The path's unit normal at each interval's first and last sample, shape (J, 2).
    dt
        Each interval's duration (s), shape (J,).
    shift_from, shift
        The recorded sample minus the one the sequences were walked from and to, at each
        interval's start and end (m), shape (J, 2) each.
    frequency
        The gait frequency ``f`` (Hz), shape ().
    interval_trial
        The candidate set (one trial at one lattice offset) each interval belongs to,
        shape (J,) int (0 for the padding, which adds nothing).
    trial_group
        The trial of each candidate set, shape (T,) int, padded with −1 to a multiple of
        8: the likelihood of a trial with several candidate sets is their mean
        (:func:`tracking_log_likelihood`).
    """

    latent: LatentArrays
    rows: np.ndarray
    block_interval: np.ndarray
    last_block: np.ndarray
    normal_from: np.ndarray
    normal_to: np.ndarray
    dt: np.ndarray
    shift_from: np.ndarray
    shift: np.ndarray
    frequency: np.ndarray
    interval_trial: np.ndarray
    trial_group: np.ndarray

    @property
    def F(self) -> np.ndarray:
        """Unit Q-values of the distinct decision states, shape (U, N, A)."""
        return self.latent.F

    @property
    def window(self) -> int:
        """Headings considered at each sample."""
        return self.latent.window

    @property
    def n_intervals(self) -> int:
        """Number of intervals J (with the padding)."""
        return self.latent.n_intervals

    def log_likelihood(
        self, w: jax.Array, eta: jax.Array, bias: jax.Array | None, sigma: jax.Array
    ) -> jax.Array:
        """:func:`tracking_log_likelihood` (``sigma``: the tracker's noise, isotropic)."""
        return tracking_log_likelihood(self, w, eta, bias, sigma)


def tracking_arrays(
    candidates: list[Candidates],
    features: object,
    frequency: float,
    *,
    shift: list[np.ndarray] | None = None,
    groups: list[int] | None = None,
) -> TrackingArrays:
    """Stack trials' candidates for :func:`tracking_log_likelihood`.

    Parameters
    ----------
    candidates
        One per trial (or, with ``groups``, per trial and lattice offset), all with the
        same window.
    features
        ``states (P, N) -> unit Q-values (P, N, A)``.
    frequency
        The gait frequency (Hz).
    shift
        Per trial, the recorded samples minus those the candidates were walked between,
        shape (K, 2) each; ``None``: none.
    groups
        The trial of each candidate set, when a trial has several (its lattice offset
        summed over with a uniform prior); ``None``: one set per trial.

    Returns
    -------
    TrackingArrays
    """
    latent = latent_arrays(candidates, features)
    trial_of_set = np.arange(len(candidates)) if groups is None else np.asarray(groups, int)
    R, S = latent.actions.shape
    U = len(latent.F)
    Rp, Up = padded_sizes(R, U, 8192, 1024)
    pad_rows = ((0, Rp - R), (0, MAX_DECISIONS - S))
    J = latent.n_intervals
    Jp = _interval_bucket(J)  # padded with empty intervals that restart the chain
    latent = LatentArrays(
        F=np.pad(latent.F, ((0, Up - U), (0, 0), (0, 0))),
        code=np.pad(latent.code, ((0, Rp - R), (0, 0), (0, MAX_DECISIONS - S))),
        actions=np.pad(latent.actions, pad_rows),
        mask=np.pad(latent.mask, pad_rows),
        end_offset=np.pad(latent.end_offset, ((0, Rp - R), (0, 0))),
        end_normal=np.pad(latent.end_normal, ((0, Rp - R), (0, 0))),
        row_interval=np.pad(latent.row_interval, (0, Rp - R), constant_values=-1),
        segment=np.pad(latent.segment, (0, Rp - R)),
        restart=np.pad(latent.restart, (0, Jp - J), constant_values=True),
        interval_trial=np.pad(trial_of_set[latent.interval_trial], (0, Jp - J), constant_values=-1),
        weight=np.pad(latent.weight, (0, Jp - J)),
        window=latent.window,
    )
    d2 = np.sum(latent.end_offset[:R] ** 2, axis=1)
    interval = latent.row_interval[:R]
    counts = np.bincount(interval, minlength=J)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    per_interval_rows = [np.zeros(0, int)] * J
    for j in np.flatnonzero(counts):
        r = first[j] + np.arange(counts[j])  # rows are in interval order
        per_interval_rows[j] = r[np.argsort(d2[r], kind="stable")[:ROW_CAP]]
    if shift is None:
        shift = [np.zeros((c.n_intervals + 1, 2)) for c in candidates]
    T = len(candidates)
    trial_group = np.full(_bucket(T, 8), -1)
    trial_group[:T] = np.arange(T) if groups is None else groups
    interval_trial = np.zeros(Jp, int)
    interval_trial[:J] = np.repeat(np.arange(T), [c.n_intervals for c in candidates])

    def per_interval(parts: list[np.ndarray]) -> np.ndarray:
        whole = np.concatenate(parts).astype(np.float32)
        return np.pad(whole, ((0, Jp - J),) + ((0, 0),) * (whole.ndim - 1))

    return TrackingArrays(
        latent=latent,
        **_blocks(per_interval_rows, Jp),
        normal_from=per_interval([c.normal[:-1] for c in candidates]),
        normal_to=per_interval([c.normal[1:] for c in candidates]),
        dt=per_interval([np.diff(c.times) for c in candidates]),
        shift_from=per_interval([s[:-1] for s in shift]),
        shift=per_interval([s[1:] for s in shift]),
        frequency=np.float32(frequency),
        interval_trial=interval_trial,
        trial_group=trial_group,
    )


def _inverse_2x2(S: jax.Array) -> tuple[jax.Array, jax.Array]:
    det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    top = jnp.stack([S[..., 1, 1], -S[..., 0, 1]], -1)
    bottom = jnp.stack([-S[..., 1, 0], S[..., 0, 0]], -1)
    adj = jnp.stack([top, bottom], -2)
    return adj / det[..., None, None], det


def tracking_log_likelihood(
    arrays: TrackingArrays,
    w: jax.Array,
    eta: jax.Array,
    bias: jax.Array | None,
    sigma: jax.Array,
    *,
    means: bool = False,
    per_interval: bool = False,
) -> jax.Array | tuple[jax.Array, tuple[jax.Array, jax.Array]]:
    """``log p(samples | w, η, b, σ, f)`` with the body and the gait hidden (module docstring).

    Parameters
    ----------
    arrays
        From :func:`tracking_arrays`.
    w, eta, bias
        Module weights (N,), inverse temperature (), action bias (A,) or ``None``.
    sigma
        The tracker's noise (m), shape ().
    means
        Also return the filtered body position at each interval's end, relative to the
        sample the sequences were walked to, shape (J, 2), and its variance per axis
        (the mean of the two), shape (J,).
    per_interval
        Return each interval's term instead, ``log p(y_{j+1} | y_0..y_j)`` within its
        candidate set, shape (J,) (0 for the padding), and the smallest squared
        Mahalanobis distance of any of its sequences' predicted samples from the recorded
        one under the filter's predictive covariance, shape (J,) (∞ where no sequence
        is kept): how far the world's actions fall short of the sample.

    Returns
    -------
    jax.Array
        Shape (): the sum over the trials of the log of the mean of each trial's candidate
        sets' likelihoods (their lattice offsets summed over with a uniform prior), each
        interval's term weighted by ``arrays.latent.weight`` (a trial held out adds 0); with
        ``means``, a pair (the total, and the positions and variances); with
        ``per_interval``, the pair above.
    """
    lat = arrays.latent
    W = lat.window
    logits = eta * jnp.einsum("una,n->ua", lat.F, w)
    if bias is not None:
        logits = logits + bias
    logp = jax.nn.log_softmax(logits, axis=-1)
    policy = sequence_log_policy(logp, lat.code, lat.actions, lat.mask)  # (R,)
    rows = jnp.asarray(arrays.rows)
    valid = rows >= 0
    r = jnp.maximum(rows, 0)
    segment = jnp.asarray(lat.segment)[r]
    start, end = segment // W % W, segment % W
    uniform = jnp.full(W, -jnp.log(W))
    noise = sigma**2 * jnp.eye(2)
    step = partial(_filter_step, uniform=uniform, noise=noise, frequency=arrays.frequency)

    # each block sees its interval's samples (the empty interval J pads the blocks), and
    # an interval's first and last blocks are where the block's interval changes
    bj = jnp.asarray(arrays.block_interval)
    first = jnp.concatenate([jnp.ones(1, bool), bj[1:] != bj[:-1]])
    last = jnp.concatenate([bj[1:] != bj[:-1], jnp.ones(1, bool)])

    def at_block(x: np.ndarray, blank: float) -> jax.Array:
        x = jnp.asarray(x)
        return jnp.concatenate([x, jnp.full((1, *x.shape[1:]), blank, x.dtype)])[bj]

    xs = (
        policy[r],
        valid,
        jnp.asarray(lat.end_offset)[r],
        start,
        end,
        at_block(arrays.normal_from, 0.0),
        at_block(arrays.normal_to, 0.0),
        at_block(arrays.dt, 1.0),
        at_block(lat.restart, True) & first,
        at_block(arrays.shift_from, 0.0),
        at_block(arrays.shift, 0.0),
        first,
        last,
    )
    n0 = jnp.asarray(arrays.normal_from)[0]
    init = (
        (uniform, jnp.zeros((W, 4)), _body_prior(n0, W=W, noise=noise)),
        _empty_sums(W),
    )
    _, (norms, body, var, misses) = jax.lax.scan(step, init, xs)
    ends = jnp.asarray(arrays.last_block)
    norms, body, var, misses = norms[ends], body[ends], var[ends], misses[ends]
    if per_interval:
        return norms, misses
    weighted = norms * jnp.asarray(lat.weight)  # 0 for the trials held out
    ell = jax.ops.segment_sum(weighted, jnp.asarray(arrays.interval_trial), len(arrays.trial_group))
    total = _mean_per_trial(ell, jnp.asarray(arrays.trial_group))
    return (total, (body, var)) if means else total


def _body_prior(n: jax.Array, *, W: int, noise: jax.Array) -> jax.Array:
    """The filter's state covariance (W, 4, 4) at a chain's first sample: the body there
    minus the sway (along the path's normal ``n``) and the noise; the oscillator N(0, a²)."""
    a2 = SWAY_PRIOR_M**2
    P = jnp.zeros((4, 4))
    P = P.at[:2, :2].set(a2 * jnp.outer(n, n) + noise)
    P = P.at[:2, 2].set(-a2 * n).at[2, :2].set(-a2 * n)
    return jnp.broadcast_to(P.at[2, 2].set(a2).at[3, 3].set(a2), (W, 4, 4))


def _empty_sums(W: int) -> tuple[jax.Array, ...]:
    """The sums over an interval's sequences before its first block: per end heading the
    largest log weight (W,), the weights' sum (W,), their sums of the updated states (W, 4),
    of the start headings (W, W) and of the states' outer products (W, 16), and the
    smallest Mahalanobis distance ()."""
    return (
        jnp.full(W, _NEG),
        jnp.zeros(W),
        jnp.zeros((W, 4)),
        jnp.zeros((W, W)),
        jnp.zeros((W, 16)),
        jnp.asarray(jnp.inf),
    )


def _filter_step(
    carry: tuple, x: tuple, *, uniform: jax.Array, noise: jax.Array, frequency: jax.Array
) -> tuple:
    """One block of an interval's candidate sequences in :func:`tracking_log_likelihood`'s
    filter. The carry holds the heading probabilities ``alpha`` (W,) and each heading's
    body mean (W, 4) and covariance (W, 4, 4) at the interval's start, and the sums over
    the interval's blocks so far (:func:`_empty_sums`); at its last block the sequences,
    mixed, give the state at the next sample and the interval's terms."""
    W = uniform.shape[0]
    prior = partial(_body_prior, W=W, noise=noise)
    I2, I4 = jnp.eye(2), jnp.eye(4)
    drift = jnp.diag(jnp.array([DRIFT_M, DRIFT_M, SWAY_DRIFT_M, SWAY_DRIFT_M]) ** 2)
    (alpha, mu, P), sums = carry
    pol, ok, e, m0, m1, n0, n1, dt, restart, c0, c, first, last = x
    sums = jax.tree.map(lambda a, b: jnp.where(first, a, b), _empty_sums(W), sums)
    alpha = jnp.maximum(jnp.where(restart, uniform, alpha), _NEG)
    # at a chain's start the body is at the recorded sample (minus sway and noise)
    mu = jnp.where(restart, jnp.concatenate([c0, jnp.zeros(2)])[None], mu)
    P = jnp.where(restart, prior(n0), P)
    th = 2 * jnp.pi * frequency * dt
    F = I4.at[2:, 2:].set(jnp.array([[jnp.cos(th), -jnp.sin(th)], [jnp.sin(th), jnp.cos(th)]]))
    Pp = F @ P @ F.T + drift  # (W, 4, 4), per start heading
    H = jnp.concatenate([I2, n1[:, None], jnp.zeros((2, 1))], axis=1)  # (2, 4)
    Sinv, det = _inverse_2x2(H @ Pp @ H.T + noise)
    K = Pp @ H.T @ Sinv  # (W, 4, 2)
    Pu = (I4 - K @ H) @ Pp
    xr = (mu @ F.T)[m0] + jnp.concatenate([e, jnp.zeros_like(e)], axis=-1)  # (Rm, 4)
    z = xr @ H.T - c  # predicted minus recorded sample
    maha = jnp.einsum("ri,rij,rj->r", z, Sinv[m0], z)
    ll = -0.5 * maha - 0.5 * jnp.log(det)[m0] - jnp.log(2 * jnp.pi)
    xu = xr - jnp.einsum("rij,rj->ri", K[m0], z)
    lw = jnp.where(ok, alpha[m0] + pol + ll, _NEG)
    # the sums of this block added to those of the interval's blocks before it, all
    # relative to the largest log weight so far (which cancels: no gradient through it)
    top0, total, mu_sum, start_sum, outer_sum, miss = sums
    top = jax.ops.segment_max(lw, m1, W)
    top = jax.lax.stop_gradient(jnp.maximum(jnp.maximum(top0, top), _NEG))
    scale = jnp.exp(top0 - top)
    wr = jnp.exp(lw - top[m1]) * ok
    outer = (xu[:, :, None] * xu[:, None, :]).reshape(-1, 16)
    total = total * scale + jax.ops.segment_sum(wr, m1, W)
    mu_sum = mu_sum * scale[:, None] + jax.ops.segment_sum(wr[:, None] * xu, m1, W)
    by = jax.ops.segment_sum(wr, m1 * W + m0, W * W).reshape(W, W)
    start_sum = start_sum * scale[:, None] + by
    outer_sum = outer_sum * scale[:, None] + jax.ops.segment_sum(wr[:, None] * outer, m1, W)
    miss = jnp.minimum(miss, jnp.min(jnp.where(ok, maha, jnp.inf)))
    sums = (top, total, mu_sum, start_sum, outer_sum, miss)
    # the interval's end: the sequences mixed per end heading
    hit = top > _NEG / 2
    new = jnp.where(hit, jnp.log(jnp.maximum(total, 1e-30)) + top, _NEG)
    inv = 1.0 / jnp.maximum(total, 1e-30)
    mu_new = mu_sum * inv[:, None]
    by_start = start_sum * inv[:, None]
    second = (outer_sum * inv[:, None]).reshape(W, 4, 4)
    P_new = jnp.einsum("wm,mij->wij", by_start, Pu) + second
    P_new = P_new - mu_new[:, :, None] * mu_new[:, None, :]
    P_new = jnp.where(hit[:, None, None], P_new, prior(n1))
    mu_new = jnp.where(hit[:, None], mu_new, 0.0)
    norm = jax.nn.logsumexp(new)
    reached = norm > _NEG / 2
    alpha_new = jnp.where(reached, new - norm, uniform)
    prob = jnp.exp(alpha_new)
    mean = prob @ mu_new[:, :2]
    within = (P_new[:, 0, 0] + P_new[:, 1, 1]) / 2
    between = jnp.sum((mu_new[:, :2] - mean) ** 2, axis=-1) / 2
    out = (jnp.where(reached, norm, 0.0), mean, prob @ (within + between), miss)
    state = jax.tree.map(
        lambda a, b: jnp.where(last, a, b), (alpha_new, mu_new, P_new), (alpha, mu, P)
    )
    return (state, sums), out


def _mean_per_trial(ell: jax.Array, group: jax.Array) -> jax.Array:
    """``Σ_trials log mean exp(ell)`` over each trial's candidate sets (``group`` −1: none)."""
    T = ell.shape[0]
    used = group >= 0
    g = jnp.maximum(group, 0)
    top = jax.ops.segment_max(jnp.where(used, ell, -jnp.inf), g, T)
    top = jax.lax.stop_gradient(jnp.where(jnp.isfinite(top), top, 0.0))
    rel = jnp.where(used, ell - top[g], -jnp.inf)
    total = jax.ops.segment_sum(jnp.exp(rel), g, T)
    count = jax.ops.segment_sum(used.astype(ell.dtype), g, T)
    have = count > 0
    return jnp.sum(jnp.where(have, top + jnp.log(jnp.where(have, total / count, 1.0)), 0.0))


def _parameters(
    est: dict, sigma: float
) -> tuple[jax.Array, jax.Array, jax.Array | None, jax.Array]:
    """``(w, η, bias, σ)`` of an estimate as the compiled functions take them."""
    bias = est.get("action_bias")
    return (
        jnp.asarray(est["w"], jnp.float32),
        jnp.float32(est["eta"]),
        None if bias is None else jnp.asarray(bias, jnp.float32),
        jnp.float32(sigma),
    )


@jax.jit
def _per_interval(
    arrays: TrackingArrays, w: jax.Array, eta: jax.Array, bias: jax.Array | None, sigma: jax.Array
) -> jax.Array:
    return tracking_log_likelihood(arrays, w, eta, bias, sigma, per_interval=True)


def set_log_likelihoods(arrays: TrackingArrays, est: dict, sigma: float) -> np.ndarray:
    """Each candidate set's log likelihood at the estimate ``est`` (``arrays``, ``est`` and
    ``sigma`` as for :func:`interval_terms`: the sum of its intervals' terms).

    Returns
    -------
    numpy.ndarray
        Shape (T,), one per candidate set (trial and lattice offset) in the order given.
    """
    norms, _ = interval_terms(arrays, est, sigma)
    T = int(np.sum(arrays.trial_group >= 0))
    return np.bincount(arrays.interval_trial, norms, minlength=T)[:T]


def interval_terms(
    arrays: TrackingArrays, est: dict, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each interval's log likelihood and how far its nearest sequence ends from the next
    sample, at ``est``.

    Parameters
    ----------
    arrays
        From :func:`tracking_arrays`.
    est
        ``w``, ``eta`` and ``action_bias`` (or ``None``).
    sigma
        The tracker's noise (m).

    Returns
    -------
    log_likelihood : numpy.ndarray
        Shape (J,) (the intervals of every candidate set in order, then the padding's 0):
        ``log p(y_{j+1} | y_0..y_j)`` within its candidate set.
    misses : numpy.ndarray
        Shape (J,) (the padding's ∞): the smallest squared Mahalanobis distance of a
        sequence's predicted sample from the recorded one under the filter's predictive
        covariance (χ² with 2 degrees of freedom for the walker's own sequence); ∞ where
        no sequence was kept.
    """
    norms, misses = _per_interval(device_arrays(arrays), *_parameters(est, sigma))
    return np.asarray(norms, float), np.asarray(misses, float)


@jax.jit
def _filtered(
    arrays: TrackingArrays, w: jax.Array, eta: jax.Array, bias: jax.Array | None, sigma: jax.Array
) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
    return tracking_log_likelihood(arrays, w, eta, bias, sigma, means=True)


def filtered_body(
    arrays: TrackingArrays, walked: list[np.ndarray], est: dict, sigma: float
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The body path at every sample, filtered at the estimate ``est``, and its uncertainty.

    Parameters
    ----------
    arrays
        From :func:`tracking_arrays`, one candidate set per trial.
    walked
        Per trial, the samples its candidates were walked between, shape (K, 2) each.
    est, sigma
        As for :func:`interval_terms`.

    Returns
    -------
    body : list of numpy.ndarray
        Per trial, shape (K, 2): the filtered body position (the sample itself at a
        chain's start).
    sd : list of numpy.ndarray
        Per trial, shape (K,): the filter's sd of that position per axis (the mean of
        the two axes' variances; at a chain's start, the sway's prior and the noise:
        ``√(a²/2 + σ²)``).
    """
    data = device_arrays(arrays)
    _, (body, var) = _filtered(data, *_parameters(est, sigma))
    body, var = np.asarray(body, float), np.asarray(var, float)
    first = np.sqrt(SWAY_PRIOR_M**2 / 2 + float(sigma) ** 2)
    out, sds, base = [], [], 0
    for y in walked:
        n = len(y) - 1
        corrected = np.array(y, float)
        corrected[1:] += body[base : base + n]  # 0 where an interval has none
        # where no sequence reached a sample, the filter restarts from the prior's spread
        sds.append(np.concatenate([[first], np.sqrt(np.maximum(var[base : base + n], 0))]))
        out.append(corrected)
        base += n
    return out, sds
