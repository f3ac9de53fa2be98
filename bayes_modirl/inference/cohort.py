r"""A cohort's data for the hierarchical model: collapsed rows, subject coordinates, whitening.

Three things make a cohort of hundreds of subjects cheap and well-shaped for NUTS.

**Collapsed rows per subject.** As in the single-subject fit
(:mod:`~bayes_modirl.inference.sufficient`), each subject's steps are grouped by distinct
feature row, with the number of times each action was taken there. :func:`cohort_arrays`
pads the subjects' rows to one count ``R`` and puts them last, ``F`` (N, A, S, R) and
``counts`` (A, S, R), so the likelihood runs along long contiguous vectors.

**Subject coordinates.** A subject's coordinates ``ψ`` (K,) are the ones the population model
speaks of: the centred log-ratio coordinates ``y`` (N − 1) of its weights in an orthonormal
zero-sum basis ``V`` (N, N − 1), ``w = softmax(V y)``; ``l = log η`` when η is free; and,
with an action bias, its coordinates ``c`` (A − 1) in the zero-sum basis of the actions,
``b = V_A c`` (:func:`subject_parameters`). The logits are ``Σ_n β_n F_n + b`` with
``log β = log w + l``.

**Whitening by each subject's own likelihood.** :func:`subject_laplace` finds every
subject's mode of its likelihood in ``ψ`` (under a weak prior, so that a weight the data
cannot bound stays finite) and the inverse curvature there. Each block of coordinates
(weights, η, bias) is then sampled either *centred* — ``ψ_I = ψ̂_I + B_s (ψ_J − ψ̂_J) + L_s
v_s``, an affine change of variables (constant Jacobian) that makes the subject's
likelihood close to a standard normal in ``v``, the block-diagonal dense metric that NUTS's
diagonal adaptation cannot learn for hundreds of subjects — or *non-centred*, ``ψ_J =
location + scale · ξ`` with ``ξ`` standard normal, which is the better form when subjects
differ less than their data can tell (a population spread near zero would otherwise make a
funnel). :func:`choose_centring` decides per block from the Laplace estimates: centred when
the spread of the subjects' estimates around their group's mean exceeds
:data:`CENTRE_RATIO` times the typical variance of one estimate (the population variance is
then clearly larger than the noise of one subject). ``B_s`` and ``L_s`` are the conditional
regression and Cholesky factor of the Laplace covariance of the centred block given the
non-centred ones (:func:`conditional_whitening`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from bayes_modirl.inference.sufficient import bucket_size, collapse

__all__ = [
    "CohortArrays",
    "Laplace",
    "Whitening",
    "choose_centring",
    "chosen_features",
    "cohort_arrays",
    "cohort_log_likelihood",
    "conditional_whitening",
    "laplace_centre",
    "laplace_covariance",
    "logistic_normal_scale",
    "split_coordinates",
    "subject_blocks",
    "subject_dims",
    "subject_laplace",
    "subject_parameters",
    "zero_sum_basis",
]

#: Scale of the weak normal prior on ψ under which :func:`subject_laplace` finds the modes.
LAPLACE_PRIOR_SCALE: float = 3.0
#: Inverse temperature at the centre of that prior (the single-subject prior's median).
LAPLACE_PRIOR_ETA: float = 10.0
#: A block is centred when its estimates vary across subjects by more than this many times
#: the variance of one estimate: the population spread is then well above one subject's
#: noise (by √3 in sd at the threshold, the theoretical crossover being 1). The margin
#: keeps a spread near zero, where a centred form makes a funnel, non-centred; 50 simulated
#: subjects of one η (spread 0) gave a ratio of 2.5 from noise alone.
CENTRE_RATIO: float = 4.0


class CohortArrays(NamedTuple):
    """A cohort's collapsed data, rows last.

    Attributes
    ----------
    F : numpy.ndarray, shape (N, A, S, R)
        Distinct feature rows of every subject (zero on padding); with free γ the module
        state indices (as numbers, constant over the action axis).
    counts : numpy.ndarray, shape (A, S, R)
        Number of the subject's steps in row r that took action a (zero on padding).
    """

    F: np.ndarray
    counts: np.ndarray

    @property
    def n_rows(self) -> int:
        """Padded number of rows per subject R."""
        return int(self.F.shape[-1])


class Laplace(NamedTuple):
    """Every subject's likelihood mode and inverse curvature in its coordinates ψ.

    Attributes
    ----------
    loc : numpy.ndarray, shape (S, K)
    cov : numpy.ndarray, shape (S, K, K)
        The inverse curvature of the subject's log-likelihood (plus the weak prior) at
        ``loc``.
    """

    loc: np.ndarray
    cov: np.ndarray


class Whitening(NamedTuple):
    """The centred coordinates' affine map ``ψ_I = loc_I + B (ψ_J − loc_J) + L v``.

    Attributes
    ----------
    loc : numpy.ndarray, shape (S, K)
        The subjects' modes (all coordinates).
    regression : numpy.ndarray, shape (S, |I|, |J|)
        ``Σ_IJ Σ_JJ⁻¹`` of the Laplace covariance.
    scale_tril : numpy.ndarray, shape (S, |I|, |I|)
        Cholesky factor of ``Σ_II − Σ_IJ Σ_JJ⁻¹ Σ_JI``.
    """

    loc: np.ndarray
    regression: np.ndarray
    scale_tril: np.ndarray


def zero_sum_basis(n: int) -> np.ndarray:
    """An orthonormal basis of the vectors of length ``n`` that sum to zero.

    Returns
    -------
    numpy.ndarray, shape (n, n - 1)
        Columns orthonormal and orthogonal to the vector of ones (Helmert contrasts).
    """
    V = np.zeros((n, n - 1))
    for k in range(1, n):
        V[:k, k - 1] = 1.0 / np.sqrt(k * (k + 1))
        V[k, k - 1] = -k / np.sqrt(k * (k + 1))
    return V


def logistic_normal_scale(sigma: ArrayLike) -> jax.Array:
    """Cholesky factor of the population covariance of a subject's weight coordinates y.

    The logistic-normal population draws ``w = softmax(μ + σ ⊙ z)`` with ``z`` zero-sum
    standard normal, ``z = V ε``. In the basis ``V`` the centred log-ratios are then
    ``y = Vᵀ μ + Vᵀ D V ε`` (``D = diag(σ)``), normal with covariance
    ``Vᵀ D P D V`` (``P = V Vᵀ`` the centring projector).

    Parameters
    ----------
    sigma : array_like, shape (..., N)
        Spreads σ of the logits.

    Returns
    -------
    jax.Array, shape (..., N − 1, N − 1)
    """
    sigma = jnp.asarray(sigma)
    V = jnp.asarray(zero_sum_basis(sigma.shape[-1]), sigma.dtype)
    DV = sigma[..., :, None] * V  # (..., N, N - 1)
    cov = jnp.swapaxes(DV, -1, -2) @ (DV - DV.mean(axis=-2, keepdims=True))
    return jnp.linalg.cholesky(cov)


def subject_blocks(
    n_modules: int, n_actions: int, *, eta_free: bool, action_bias: bool
) -> dict[str, tuple[int, int]]:
    """The blocks of a subject's coordinates ψ: name → (start, stop).

    ``"weights"`` (N − 1 coordinates), ``"eta"`` (1, when η is free), ``"bias"`` (A − 1,
    with an action bias), in this order.
    """
    out = {"weights": (0, n_modules - 1)}
    k = n_modules - 1
    if eta_free:
        out["eta"] = (k, k + 1)
        k += 1
    if action_bias:
        out["bias"] = (k, k + n_actions - 1)
    return out


def subject_dims(n_modules: int, n_actions: int, *, eta_free: bool, action_bias: bool) -> int:
    """Number K of a subject's coordinates ψ (see the module docstring)."""
    blocks = subject_blocks(n_modules, n_actions, eta_free=eta_free, action_bias=action_bias)
    return max(stop for _, stop in blocks.values())


def subject_parameters(
    psi: ArrayLike,
    n_modules: int,
    n_actions: int,
    eta: ArrayLike | None,
    action_bias: bool,
) -> tuple[jax.Array, jax.Array | None]:
    """``log β`` and the action bias of subject coordinates ψ.

    Parameters
    ----------
    psi : array_like, shape (..., K)
    n_modules, n_actions : int
        N and A.
    eta : float, optional
        The fixed inverse temperature (``None``: η is free and ``ψ[N − 1] = log η``).
    action_bias : bool
        Whether ψ ends with the A − 1 coordinates of an action bias.

    Returns
    -------
    log_beta : jax.Array, shape (..., N)
    bias : jax.Array, shape (..., A), or None
        Zero-sum.
    """
    psi = jnp.asarray(psi)
    N, A = n_modules, n_actions
    V = jnp.asarray(zero_sum_basis(N), psi.dtype)
    log_w = jax.nn.log_softmax(psi[..., : N - 1] @ V.T, axis=-1)
    if eta is None:
        log_beta, k = log_w + psi[..., N - 1, None], N
    else:
        log_beta, k = jnp.log(jnp.asarray(eta, psi.dtype)) + log_w, N - 1
    bias = None
    if action_bias:
        bias = psi[..., k : k + A - 1] @ jnp.asarray(zero_sum_basis(A), psi.dtype).T
    return log_beta, bias


def cohort_log_likelihood(
    F: ArrayLike,
    counts: ArrayLike,
    log_beta: ArrayLike,
    bias: ArrayLike | None = None,
    chosen: ArrayLike | None = None,
) -> jax.Array:
    """Log-likelihood of every subject's collapsed actions.

    Each row's term is formed before the sums (its log-normaliser shifted by the row's
    largest logit), so that the large totals of chosen logits and log-normalisers never
    cancel in float32.

    Parameters
    ----------
    F : array_like, shape (N, A, S, R)
    counts : array_like, shape (A, S, R)
    log_beta : array_like, shape (S, N)
    bias : array_like, shape (S, A), optional
    chosen : array_like, shape (N, S, R), optional
        ``Σ_a counts[a] F[:, a]``, the summed features of the actions taken in each row
        (:func:`chosen_features`): given, the chosen logits cost N multiply-adds per row
        instead of A (a fifth less time per gradient for 200 subjects).

    Returns
    -------
    jax.Array, shape (S,)
    """
    F = jnp.asarray(F)
    beta = jnp.exp(jnp.asarray(log_beta, F.dtype))
    counts = jnp.asarray(counts, F.dtype)
    z = F[0] * beta[None, :, 0, None]
    for n in range(1, F.shape[0]):
        z = z + F[n] * beta[None, :, n, None]  # (A, S, R)
    if bias is not None:
        bias = jnp.asarray(bias, F.dtype)
        z = z + bias.T[:, :, None]
    top = jax.lax.stop_gradient(z.max(axis=0))  # (S, R)
    total = jnp.sum(counts, axis=0)  # (S, R)
    log_norm = top + jnp.log(jnp.sum(jnp.exp(z - top[None]), axis=0))
    if chosen is None:
        row = jnp.sum(counts * z, axis=0) - total * log_norm
        return jnp.sum(row, axis=-1)
    chosen = jnp.asarray(chosen, F.dtype)
    picked = chosen[0] * beta[:, 0, None]
    for n in range(1, chosen.shape[0]):
        picked = picked + chosen[n] * beta[:, n, None]
    out = jnp.sum(picked - total * log_norm, axis=-1)
    if bias is not None:  # the bias of the actions taken, per subject
        out = out + jnp.sum(bias * jnp.sum(counts, axis=2).T, axis=-1)
    return out


def chosen_features(F: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``Σ_a counts[a] F[:, a]``: the summed features of the actions taken in each row.

    Parameters
    ----------
    F : numpy.ndarray, shape (N, A, S, R)
    counts : numpy.ndarray, shape (A, S, R)

    Returns
    -------
    numpy.ndarray, shape (N, S, R), in ``F``'s dtype (summed in float64)
    """
    out = np.einsum("nasr,asr->nsr", np.asarray(F, np.float64), np.asarray(counts, np.float64))
    return out.astype(np.asarray(F).dtype)


def cohort_arrays(
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    *,
    collapse_rows: bool = True,
    dtype: np.dtype | type = np.float32,
) -> CohortArrays:
    """Collapse every subject's steps to distinct rows and pad them to one count.

    Parameters
    ----------
    F : numpy.ndarray, shape (S, T, N, A)
        Padded unit Q-values (or state codes) per subject and step.
    actions : numpy.ndarray of int, shape (S, T)
    mask : numpy.ndarray of bool, shape (S, T)
        False on padding.
    collapse_rows : bool, default True
        Group each subject's identical rows (exact); ``False`` keeps one row per step.
    dtype
        Floating type of the arrays.

    Returns
    -------
    CohortArrays
        The padded row count R is a :func:`~bayes_modirl.inference.sufficient.bucket_size`,
        so that cohorts of similar size share compiled programs.
    """
    F = np.asarray(F)
    S, T, N, A = F.shape
    mask = np.asarray(mask, bool)
    actions = np.asarray(actions)
    if not collapse_rows:
        counts = np.zeros((S, T, A))
        s, t = np.nonzero(mask)
        counts[s, t, actions[s, t]] = 1.0
        return CohortArrays(
            np.ascontiguousarray(np.moveaxis(F, (0, 1), (2, 3)), dtype=dtype),
            np.ascontiguousarray(np.moveaxis(counts, 2, 0), dtype=dtype),
        )
    parts = [collapse(F[s], actions[s], mask[s]) for s in range(S)]
    R = bucket_size(max(p.n_rows for p in parts), minimum=8)
    F_out = np.zeros((N, A, S, R), dtype)
    counts_out = np.zeros((A, S, R), dtype)
    for s, p in enumerate(parts):
        F_out[:, :, s, : p.n_rows] = np.moveaxis(p.F, 0, -1)
        counts_out[:, s, : p.n_rows] = p.counts.T
    return CohortArrays(F_out, counts_out)


def subject_laplace(
    F: np.ndarray,
    counts: np.ndarray,
    *,
    eta: float | None,
    action_bias: bool,
) -> Laplace:
    """Every subject's likelihood mode and inverse curvature in its coordinates ψ.

    The mode is found under a weak normal prior on ψ (scale :data:`LAPLACE_PRIOR_SCALE`,
    centred on equal weights at η = :data:`LAPLACE_PRIOR_ETA` and no bias), so that it is
    finite even where the data do not bound a weight, and the curvature positive definite.
    Only the sampler's coordinates depend on it; the model's posterior does not.

    Parameters
    ----------
    F : numpy.ndarray, shape (N, A, S, R)
        Feature rows (for free γ, the features at one γ).
    counts : numpy.ndarray, shape (A, S, R)
    eta : float, optional
        Fixed inverse temperature (``None``: free).
    action_bias : bool
        Whether the subjects have action biases.

    Returns
    -------
    Laplace
        ``loc`` (S, K), ``cov`` (S, K, K), in float64.
    """
    from bayes_modirl.inference.optimise import FLOAT64_FTOL, lbfgs

    N, A, S, _ = F.shape
    K = subject_dims(N, A, eta_free=eta is None, action_bias=action_bias)
    value_and_grad, hessian = _laplace_functions(eta is not None, action_bias)
    with jax.enable_x64(True):
        F64 = jnp.asarray(F, jnp.float64)
        C64 = jnp.asarray(counts, jnp.float64)
        eta64 = jnp.asarray(1.0 if eta is None else eta, jnp.float64)

        def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
            v, g = value_and_grad(jnp.asarray(x.reshape(S, K)), F64, C64, eta64)
            return float(v), np.asarray(g, np.float64).ravel()

        start = np.broadcast_to(laplace_centre(N, K, eta is None), (S, K)).ravel()
        res = lbfgs(objective, start, maxiter=2000, ftol=FLOAT64_FTOL)
        loc = res.x.reshape(S, K)
        H = np.asarray(hessian(jnp.asarray(loc), F64, C64, eta64))
    return Laplace(loc, laplace_covariance(H))


def laplace_covariance(H: np.ndarray) -> np.ndarray:
    """The inverse of curvatures ``H`` (S, K, K), symmetrised, with every eigenvalue at
    least the weak prior's precision ``1 / LAPLACE_PRIOR_SCALE²`` (so positive definite).

    Returns
    -------
    numpy.ndarray, shape (S, K, K)
    """
    H = 0.5 * (H + np.swapaxes(H, 1, 2))
    values, vectors = np.linalg.eigh(H)
    values = np.maximum(values, 1.0 / LAPLACE_PRIOR_SCALE**2)
    return np.einsum("ski,si,sji->skj", vectors, 1.0 / values, vectors)


def laplace_centre(n_modules: int, k: int, eta_free: bool) -> np.ndarray:
    """Centre (K,) of the weak prior of :func:`subject_laplace`: equal weights, η at
    :data:`LAPLACE_PRIOR_ETA` when free, no bias."""
    centre = np.zeros(k)
    if eta_free:
        centre[n_modules - 1] = np.log(LAPLACE_PRIOR_ETA)
    return centre


@functools.cache
def _laplace_functions(eta_fixed: bool, action_bias: bool) -> tuple[Callable, Callable]:
    """Compiled value-and-gradient and per-subject Hessian of the Laplace objective (the
    negative log-likelihood plus the weak prior), reused across calls of one shape."""

    def neg_log_post(psi: jax.Array, F_: jax.Array, C_: jax.Array, eta: jax.Array) -> jax.Array:
        N, A = F_.shape[:2]
        log_beta, bias = subject_parameters(psi, N, A, eta if eta_fixed else None, action_bias)
        ll = cohort_log_likelihood(F_, C_, log_beta, bias)
        centre = jnp.asarray(laplace_centre(N, psi.shape[-1], not eta_fixed), psi.dtype)
        prior = 0.5 * jnp.sum(((psi - centre) / LAPLACE_PRIOR_SCALE) ** 2, axis=-1)
        return jnp.sum(prior - ll)

    def one(psi: jax.Array, F_s: jax.Array, C_s: jax.Array, eta: jax.Array) -> jax.Array:
        return neg_log_post(psi[None], F_s[:, :, None], C_s[:, None], eta)

    return (
        jax.jit(jax.value_and_grad(neg_log_post)),
        jax.jit(jax.vmap(jax.hessian(one), in_axes=(0, 2, 1, None))),
    )


def choose_centring(
    laplace: Laplace, group: np.ndarray, blocks: dict[str, tuple[int, int]]
) -> tuple[str, ...]:
    """The blocks to sample non-centred (see the module docstring).

    A block is centred when the variance of the subjects' estimates around their group's
    mean exceeds :data:`CENTRE_RATIO` times the mean variance of one estimate, averaged over
    the block's coordinates; otherwise non-centred. With fewer than three subjects per group on
    average every block is non-centred.

    Parameters
    ----------
    laplace : Laplace
    group : numpy.ndarray of int, shape (S,)
    blocks : dict
        From :func:`subject_blocks`.

    Returns
    -------
    tuple of str
        Names of the non-centred blocks.
    """
    group = np.asarray(group)
    S = len(group)
    G = int(group.max()) + 1
    if S < 3 * G:
        return tuple(blocks)
    means = np.stack([laplace.loc[group == g].mean(axis=0) for g in range(G)])
    between = ((laplace.loc - means[group]) ** 2).sum(axis=0) / max(S - G, 1)  # (K,)
    within = np.diagonal(laplace.cov, axis1=1, axis2=2).mean(axis=0)  # (K,)
    out = []
    for name, (a, b) in blocks.items():
        if not between[a:b].mean() > CENTRE_RATIO * within[a:b].mean():
            out.append(name)
    return tuple(out)


def conditional_whitening(
    laplace: Laplace, centred: np.ndarray, noncentred: np.ndarray
) -> Whitening:
    """The affine map of the centred coordinates given the non-centred ones.

    Parameters
    ----------
    laplace : Laplace
    centred, noncentred : numpy.ndarray of int
        Indices I and J of the coordinates (together all K).

    Returns
    -------
    Whitening
    """
    c, n = np.asarray(centred, int), np.asarray(noncentred, int)
    cov = laplace.cov
    s_cc = cov[:, c[:, None], c[None, :]]
    if len(n):
        s_cn = cov[:, c[:, None], n[None, :]]
        s_nn = cov[:, n[:, None], n[None, :]]
        B = np.linalg.solve(s_nn, np.swapaxes(s_cn, 1, 2)).swapaxes(1, 2)  # (S, |I|, |J|)
        s_cc = s_cc - B @ np.swapaxes(s_cn, 1, 2)
    else:
        B = np.zeros((len(cov), len(c), 0))
    s_cc = 0.5 * (s_cc + np.swapaxes(s_cc, 1, 2))
    L = np.linalg.cholesky(s_cc) if len(c) else np.zeros((len(cov), 0, 0))
    return Whitening(laplace.loc, B, L)


def split_coordinates(
    blocks: dict[str, tuple[int, int]], noncentred: tuple[str, ...], population: str
) -> tuple[tuple[str, ...], list[int], list[int]]:
    """The non-centred blocks that apply, and the indices of the centred and non-centred
    coordinates.

    A Dirichlet population's weights are always centred (it has no location-scale form);
    names of blocks the model does not have are ignored.

    Returns
    -------
    noncentred : tuple of str
    centred_index, noncentred_index : list of int
    """
    noncentred = tuple(
        k for k in noncentred if k in blocks and not (k == "weights" and population == "dirichlet")
    )
    nonc = [i for k in noncentred for i in range(*blocks[k])]
    size = max(stop for _, stop in blocks.values())
    return noncentred, [i for i in range(size) if i not in nonc], nonc
