r"""Collapsed data: distinct feature rows and how often each action was taken in them.

The softmax likelihood depends on a step only through its feature row ``F[t]`` (N, A) and its
action, and every step with the same row contributes the same term. Grouping the steps by
distinct row ``u`` and counting the actions taken there, ``C[u, a]``, gives

.. math::

    \log L = \sum_t \log p(a_t \mid F_t) = \sum_u \sum_a C_{u a} \log p(a \mid F_u),

exactly, for the joint softmax and for the paper's factorised Eq. 14 alike: ``(F_u, C)`` is a
sufficient statistic of the data for the weights and eta. Rows are distinct *state tuples*
(not state-action pairs), because ``F[t]`` is the unit Q-table rows of the steps' module
states; the action enters only through the counts. A long recording therefore costs by the
number of distinct rows U, which grows far more slowly than the number of steps T.

:func:`collapse` finds the distinct rows exactly (rows are compared by their bit patterns,
through a 64-bit hash that is then verified row by row). :func:`bucket_size` and
:func:`pad_rows` pad the rows to a few fixed sizes with zero counts, so that compiled samplers
are reused across data sets of different sizes, and :func:`rows_last` puts the rows on the
last axis, the layout :func:`~bayes_modirl.inference.likelihood.counts_log_likelihood` takes.
Uncollapsed steps are the special case of one row per step with a single count
(:func:`one_hot_counts`), so a sampler needs only the one form.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from bayes_modirl.errors import InputError

__all__ = [
    "COLLAPSE_MIN_STEPS",
    "Collapsed",
    "bucket_size",
    "check_counts",
    "collapse",
    "expand_counts",
    "one_hot_counts",
    "pad_rows",
    "rows_last",
]

COLLAPSE_MIN_STEPS: int = 8192
"""Fewest real steps for which the samplers collapse the data by default.

Below it, the arithmetic per evaluation is too small for the collapse to win back the
compilation of a new row count; at and above it, the data are collapsed when that takes them
to a smaller shape bucket (see :func:`bucket_size`).
"""

_HASH_MULTIPLIER = np.uint64(0x100000001B3)  # FNV-1a's 64-bit prime
_VERIFY_CHUNK = 1 << 20


class Collapsed(NamedTuple):
    """Data collapsed to distinct feature rows.

    Attributes
    ----------
    F : numpy.ndarray, shape (U, N, A)
        The distinct feature rows, in order of their first step.
    counts : numpy.ndarray of int64, shape (U, A)
        ``counts[u, a]``: number of (unmasked) steps with row ``u`` and action ``a``.
    step_row : numpy.ndarray of int64, shape (T,)
        Row of every input step, ``-1`` for masked steps; ``F[step_row[t]]`` is the input's
        ``F[t]``.
    """

    F: np.ndarray
    counts: np.ndarray
    step_row: np.ndarray

    @property
    def n_rows(self) -> int:
        """Number of distinct rows U."""
        return int(self.F.shape[0])

    @property
    def n_steps(self) -> int:
        """Number of steps the counts stand for."""
        return int(self.counts.sum())


def _row_words(rows: np.ndarray) -> np.ndarray:
    """The bytes of each row as unsigned 64-bit words, shape (T, W); a view when possible."""
    flat = np.ascontiguousarray(rows).reshape(len(rows), int(np.prod(rows.shape[1:])))
    if flat.dtype.itemsize == 8:
        return flat.view(np.uint64)
    raw = flat.view(np.uint8)
    pad = (-raw.shape[1]) % 8
    if pad:
        raw = np.concatenate([raw, np.zeros((len(raw), pad), np.uint8)], axis=1)
    return raw.view(np.uint64)


def _hash_words(words: np.ndarray) -> np.ndarray:
    """A 64-bit hash of every row of ``words`` (T, W), shape (T,)."""
    h = np.zeros(len(words), np.uint64)
    for j in range(words.shape[1]):
        h *= _HASH_MULTIPLIER
        h ^= words[:, j]
    h ^= h >> np.uint64(29)
    return h


def _distinct(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First step of each distinct row (in step order) and the row of every step.

    Rows are grouped by a hash, and each step is then checked against its row's first step;
    if two different rows ever share a hash, an exact (slower) grouping is used instead.
    """
    _, first, inverse = np.unique(_hash_words(words), return_index=True, return_inverse=True)
    for start in range(0, len(words), _VERIFY_CHUNK):
        part = slice(start, start + _VERIFY_CHUNK)
        if not np.array_equal(words[part], words[first[inverse[part]]]):
            _, first, inverse = np.unique(words, axis=0, return_index=True, return_inverse=True)
            break
    order = np.argsort(first, kind="stable")  # rows numbered by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return first[order], rank[inverse.ravel()]


def collapse(F: np.ndarray, actions: np.ndarray, mask: np.ndarray | None = None) -> Collapsed:
    """Collapse steps to distinct feature rows with per-action counts (exact).

    Parameters
    ----------
    F : numpy.ndarray, shape (T, N, A)
        Feature tensor (unit Q-values of each step's module states), validated.
    actions : numpy.ndarray of int, shape (T,)
        Observed actions in ``[0, A)``.
    mask : numpy.ndarray of bool, shape (T,), optional
        ``False`` for padding steps, which are left out.

    Returns
    -------
    Collapsed
        ``counts.sum() == mask.sum()``, and ``F[step_row[t]]`` equals ``F[t]`` bit for bit on
        every unmasked step.
    """
    F = np.asarray(F)
    actions = np.asarray(actions)
    T, _, A = F.shape
    real = np.ones(T, bool) if mask is None else np.asarray(mask, bool)
    all_real = bool(real.all())
    F_real = F if all_real else F[real]
    a_real = actions if all_real else actions[real]
    first, inverse = _distinct(_row_words(F_real))
    counts = np.bincount(inverse * A + a_real, minlength=len(first) * A).reshape(len(first), A)
    step_row = np.full(T, -1, np.int64)
    step_row[real] = inverse
    return Collapsed(F_real[first], counts.astype(np.int64), step_row)


def check_counts(F: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate collapsed data given directly.

    Parameters
    ----------
    F : array_like, shape (U, N, A)
        Feature rows; finite.
    counts : array_like, shape (U, A)
        Non-negative whole numbers of steps per row and action; at least one step.

    Returns
    -------
    F : numpy.ndarray of float, shape (U, N, A)
    counts : numpy.ndarray of int64, shape (U, A)

    Raises
    ------
    InputError
        For a wrong shape or value.
    """
    F = np.asarray(F)
    if F.ndim != 3 or F.shape[0] == 0 or F.shape[1] == 0 or F.shape[2] < 2:
        raise InputError(f"F must have shape (U, N, A) with U, N >= 1 and A >= 2, got {F.shape}")
    if not (np.issubdtype(F.dtype, np.floating) or np.issubdtype(F.dtype, np.integer)):
        raise InputError(f"F must be numeric, got dtype {F.dtype}")
    F = F if np.issubdtype(F.dtype, np.floating) else F.astype(np.float64)
    if not np.all(np.isfinite(F)):
        raise InputError("F contains non-finite values (NaN or infinity)")
    counts = np.asarray(counts)
    if counts.shape != (F.shape[0], F.shape[2]):
        raise InputError(
            f"counts must have shape (U, A) = {(F.shape[0], F.shape[2])} to match F, "
            f"got {counts.shape}"
        )
    if not (np.issubdtype(counts.dtype, np.integer) or np.issubdtype(counts.dtype, np.floating)):
        raise InputError(f"counts must be whole numbers, got dtype {counts.dtype}")
    if not np.all(np.isfinite(counts)) or np.any(counts < 0) or np.any(counts != np.rint(counts)):
        raise InputError("counts must be non-negative whole numbers of steps")
    counts = counts.astype(np.int64)
    if counts.sum() == 0:
        raise InputError("counts are all zero; there is nothing to fit")
    return F, counts


def expand_counts(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steps that collapsed data stand for, ordered by row and then action.

    Parameters
    ----------
    counts : numpy.ndarray of int, shape (U, A)

    Returns
    -------
    actions : numpy.ndarray of int32, shape (T,)
    step_row : numpy.ndarray of int64, shape (T,)
        With ``T = counts.sum()``.
    """
    U, A = counts.shape
    cells = np.repeat(np.arange(U * A), counts.ravel())
    return (cells % A).astype(np.int32), cells // A


def one_hot_counts(actions: np.ndarray, mask: np.ndarray, n_actions: int) -> np.ndarray:
    """Steps as rows of their own: ``counts[t, a] = mask[t] * (actions[t] == a)``.

    Parameters
    ----------
    actions : numpy.ndarray of int, shape (T,)
    mask : numpy.ndarray of bool, shape (T,)
    n_actions : int
        Number of actions A.

    Returns
    -------
    numpy.ndarray of int64, shape (T, A)
    """
    counts = np.zeros((len(actions), n_actions), np.int64)
    counts[np.arange(len(actions)), actions] = mask
    return counts


def rows_last(
    F: np.ndarray, counts: np.ndarray, dtype: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """Transpose collapsed data to the rows-last layout of the samplers.

    Parameters
    ----------
    F : numpy.ndarray, shape (U, N, A)
    counts : numpy.ndarray, shape (U, A)
    dtype : numpy dtype, optional
        Floating type of both outputs (default: ``F``'s).

    Returns
    -------
    F : numpy.ndarray, shape (N, A, U)
    counts : numpy.ndarray of float, shape (A, U)
        Counts as floats (exact up to 2**24 steps per row and action in float32).
    """
    dtype = F.dtype if dtype is None else np.dtype(dtype)
    return (
        np.ascontiguousarray(np.moveaxis(F, 0, -1), dtype=dtype),
        np.ascontiguousarray(counts.T, dtype=dtype),
    )


def bucket_size(n: int, minimum: int = 64, per_doubling: int = 4) -> int:
    """The padded size for ``n`` rows: the smallest ``k * 2**j >= n`` with ``k`` in
    ``per_doubling .. 2 * per_doubling - 1``.

    Four sizes per doubling (the default) bound the padding to 25% of ``n`` while data sets
    of similar size share a shape, and so a compiled program; fewer sizes share more
    programs at the price of more padding (one: powers of two, up to 100%).

    Parameters
    ----------
    n : int
        Number of rows.
    minimum : int, default 64
        Smallest size returned.
    per_doubling : {1, 2, 4, 8, ...}, default 4
        Sizes per doubling, a power of two.

    Returns
    -------
    int
    """
    n = max(int(n), int(minimum), 1)
    if n <= per_doubling:
        return n
    shift = (n - 1).bit_length() - per_doubling.bit_length()  # the next power of two / k
    step = 1 << max(0, shift)
    return -(-n // step) * step


def pad_rows(size: int, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Pad every array along its first axis with zeros (``False``) to ``size`` rows.

    Zero counts (or a ``False`` mask) make the padding rows contribute nothing.

    Parameters
    ----------
    size : int
        Rows after padding; at least the arrays' length.
    *arrays : numpy.ndarray
        Arrays of the same length.

    Returns
    -------
    tuple of numpy.ndarray
    """
    out = []
    for a in arrays:
        a = np.asarray(a)
        extra = size - len(a)
        if extra < 0:
            raise ValueError(f"cannot pad {len(a)} rows to {size}")
        out.append(
            a if extra == 0 else np.concatenate([a, np.zeros((extra, *a.shape[1:]), a.dtype)])
        )
    return tuple(out)
