"""Many independent fits of equally shaped data sets at once.

A recovery study (the paper's Fig. 4 is 6,600 fits) fits the same model to many data sets of
the same shape. The batched estimators (:func:`~bayes_modirl.inference.mle.fit_mle_batch`,
:func:`~bayes_modirl.inference.paper_ml.fit_paper_ml_batch`,
:func:`~bayes_modirl.inference.gridwalk.run_gridwalk_batch`,
:func:`~bayes_modirl.inference.nuts_batch.run_nuts_batch`) run one compiled program,
:func:`jax.vmap`-ed over the data sets, on fixed-size chunks of them: every chunk reuses the
same compilation (the last one is padded by repeating a data set), memory stays bounded, and
a progress bar can advance chunk by chunk. This module holds what they share: the argument
checks, the chunked map (and its float64 form for the optimisers) and the result type.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from bayes_modirl.errors import InputError
from bayes_modirl.inference._validate import check_data

__all__ = ["BatchEstimate", "batch_seeds", "check_batch", "float64_chunks", "map_chunks"]


@dataclass(frozen=True)
class BatchEstimate:
    """Estimates of the module weights of B data sets.

    Attributes
    ----------
    method : str
        ``"mle"``, ``"map"``, ``"paper-ml"``, ``"paper-rml"``, ``"gridwalk"`` or ``"nuts"``.
    w : numpy.ndarray, shape (B, N)
        Point estimates, or posterior means for the samplers.
    eta : numpy.ndarray, shape (B,)
        The fixed eta, or its estimate.
    converged : numpy.ndarray of bool, shape (B,)
        The optimiser's convergence test (as for the single fit); for the samplers, every
        chain finished (always ``True``).
    seconds : float
        Wall time of the whole batch, compilation included.
    w_sd : numpy.ndarray, shape (B, N), optional
        Laplace standard errors (MLE) or posterior standard deviations (samplers).
    details : dict of str to numpy.ndarray
        Other per-data-set numbers, each of shape (B,) or (B, N): e.g. ``log_likelihood``,
        ``iterations``, ``kkt_residual``, ``acceptance_rate``, ``divergences``.
    """

    method: str
    w: np.ndarray
    eta: np.ndarray
    converged: np.ndarray
    seconds: float
    w_sd: np.ndarray | None = None
    details: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.w.shape[0])


def batch_seeds(seed: int | Sequence[int], n_data: int) -> np.ndarray:
    """One seed per data set: ``seed`` as given, or ``s + b`` for data set ``b`` of a first ``s``.

    Returns
    -------
    numpy.ndarray of int64, shape (n_data,)

    Raises
    ------
    InputError
        When ``seed`` is neither one integer nor ``n_data`` of them.
    """
    seeds = np.asarray(seed, dtype=np.int64)
    seeds = seeds + np.arange(n_data) if seeds.ndim == 0 else seeds
    if seeds.shape != (n_data,):
        raise InputError(f"seed must be one integer or {n_data} integers, got {seeds.shape}")
    return seeds


def check_batch(
    F: np.ndarray, actions: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate B data sets the way :func:`~bayes_modirl.inference._validate.check_data`
    validates one.

    Parameters
    ----------
    F : array_like, shape (B, T, N, A)
        Unit Q-values of every data set.
    actions : array_like of int, shape (B, T)
        Observed actions.
    mask : array_like of bool, shape (B, T), optional
        ``False`` for padding steps (data sets of different lengths padded to T).

    Returns
    -------
    F : numpy.ndarray of float, shape (B, T, N, A)
    actions : numpy.ndarray of int32, shape (B, T)
    mask : numpy.ndarray of bool, shape (B, T)

    Raises
    ------
    InputError
        Naming the first data set (by its index along the first axis) that fails a check.
    """
    F = np.asarray(F)
    actions = np.asarray(actions)
    if F.ndim != 4:
        raise InputError(f"F must have shape (B, T, N, A) for a batch, got {F.shape}")
    if F.shape[0] == 0:
        raise InputError("the batch holds no data sets")
    if actions.shape != F.shape[:2]:
        raise InputError(f"actions must have shape {F.shape[:2]} to match F, got {actions.shape}")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != F.shape[:2]:
            raise InputError(f"mask must have shape {F.shape[:2]} to match F, got {mask.shape}")
    checked = []
    for b in range(F.shape[0]):
        try:
            checked.append(check_data(F[b], actions[b], None if mask is None else mask[b]))
        except InputError as e:
            raise InputError(f"data set {b}: {e}") from None
    return tuple(np.stack(parts) for parts in zip(*checked, strict=True))  # type: ignore[return-value]


def map_chunks(
    fn: Callable[..., Any],
    batched: Sequence[np.ndarray],
    *,
    chunk: int,
    multiple: int = 1,
    progress: bool | None = None,
    desc: str = "fits",
) -> Any:
    """Apply ``fn`` to fixed-size chunks of arrays along their first axis and concatenate.

    Parameters
    ----------
    fn : callable
        ``fn(*chunk_arrays)`` returning a pytree of arrays whose leading axis is the chunk.
        It is called with the same shapes every time (so a jitted ``fn`` compiles once).
    batched : sequence of numpy.ndarray
        Arrays with a common leading length B.
    chunk : int
        Data sets per call (at most B, rounded up to a multiple of ``multiple``); the last
        chunk is padded by repeating its last data set and the padding is dropped from the
        result.
    multiple : int, default 1
        The chunk size must be a multiple of this.
    progress : bool, optional
        Show a progress bar over data sets on stderr (default: when there is more than one
        chunk).
    desc : str
        Label of the progress bar.

    Returns
    -------
    pytree of numpy.ndarray
        ``fn``'s outputs for all B data sets, leading axis B.

    Notes
    -----
    Chunks run one after another: on a CPU, JAX runs one compiled program at a time per
    device, so threads would not run chunks in parallel.
    """
    from tqdm.auto import tqdm

    n = len(batched[0])
    size = max(1, min(int(chunk), n))
    size = -(-size // multiple) * multiple
    if progress is None:
        progress = n > size
    outputs = []
    with tqdm(total=n, desc=desc, disable=not progress, file=sys.stderr, leave=False) as bar:
        for start in range(0, n, size):
            stop = min(start + size, n)
            index = np.minimum(np.arange(start, start + size), stop - 1)
            out = fn(*(a[index] for a in batched))
            outputs.append(jax.tree.map(lambda x, k=stop - start: np.asarray(x)[:k], out))
            bar.update(stop - start)
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *outputs)


def float64_chunks(
    fit_chunk: Callable[..., Any], *shared: ArrayLike, **static: Any
) -> Callable[[np.ndarray, np.ndarray, np.ndarray], Any]:
    """A chunk function for :func:`map_chunks` that fits in float64.

    Parameters
    ----------
    fit_chunk : callable
        ``fit_chunk(F, actions, mask, *shared, **static)``, a jitted fit of a chunk of C data
        sets: ``F`` (C, T, N, A), ``actions`` and ``mask`` (C, T).
    *shared : float or array_like
        Arguments the same for every data set (e.g. eta (), alpha (N,)), passed as float64.
    **static
        ``fit_chunk``'s static keyword arguments.

    Returns
    -------
    callable
        ``run(F_c, a_c, m_c)`` for :func:`map_chunks`: ``fit_chunk`` on the chunk with ``F_c``
        and ``shared`` as float64, inside :func:`jax.enable_x64` (in whichever thread runs
        the chunk).
    """

    def run(F_c: np.ndarray, a_c: np.ndarray, m_c: np.ndarray) -> Any:
        with jax.enable_x64(True):
            wide = (jnp.asarray(x, jnp.float64) for x in shared)
            return fit_chunk(jnp.asarray(F_c, jnp.float64), a_c, m_c, *wide, **static)

    return run
