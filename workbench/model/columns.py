"""Broadcast arithmetic along a short last axis, one column at a time.

numpy runs ``a + v`` for ``a (..., K)`` and ``v (K,)`` (or ``v (..., 1, K)``, or a maximum along
the last axis) with an inner loop over the last axis; with ``K`` of a few components that costs
more than the arithmetic. The same operations column by column (``a[..., k] += v[..., k]``)
run long inner loops and give the same numbers bit for bit: every element gets the one operation
it would get broadcast. Only operations whose result does not depend on an order of summation are
written this way (a sum along the last axis is left to numpy, which fixes its order).

The component-major counterparts (``sum_rows``, ``logsumexp_rows``) take the transposed ``(K, ...)``
array, as the E-step keeps it (``workbench.model.e_step``): each row is one long inner loop; their
sum over the few rows is numpy's left-to-right order of a short last axis.
"""

from __future__ import annotations

import numpy as np

# Up to this many columns the column-by-column sum is faster than numpy's broadcast (measured).
FEW_COLUMNS = 4


def add_last(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``a += v`` in place, for ``v`` broadcastable to ``a (..., K)`` along its last axis of size
    ``K`` (``v (K,)``, ``(..., 1, K)``, ...); column by column for few columns. Returns ``a``."""
    if a.shape[-1] > FEW_COLUMNS:
        a += v
        return a
    for k in range(a.shape[-1]):
        a[..., k] += v[..., k]
    return a


def last_max(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=-1, keepdims=True)`` for ``a (..., K)`` with ``K >= 1`` (a maximum is exact
    in any order; NaN propagates as there)."""
    peak = a[..., :1].copy()
    for k in range(1, a.shape[-1]):
        np.maximum(peak[..., 0], a[..., k], out=peak[..., 0])
    return peak


def logsumexp_last(a: np.ndarray) -> np.ndarray:
    """``log sum exp`` along the last axis of ``a (..., K)``, kept as ``(..., 1)``: the numbers of
    ``gaussian.logsumexp(a, axis=-1, keepdims=True)``, with the maximum taken column by column."""
    peak = last_max(a)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    shifted = a - peak  # a column broadcasts fast
    with np.errstate(divide="ignore"):
        return np.log(np.exp(shifted, out=shifted).sum(axis=-1, keepdims=True)) + peak


# numpy sums a last axis of up to this many entries from left to right (longer ones pairwise).
FEW_ROWS = 7


def sum_rows(a: np.ndarray) -> np.ndarray:
    """``a (K, ...)`` summed over its first axis, ``(...)``: the numbers of numpy's sum of the
    point-major ``(..., K)`` array along its last axis, which for ``K <= FEW_ROWS`` is the sum from
    left to right (``tests/test_model_fit_fast_paths`` holds them equal), row by row here: long
    inner loops. More rows: numpy's own sum of the point-major copy."""
    if a.shape[0] > FEW_ROWS:
        return np.ascontiguousarray(np.moveaxis(a, 0, -1)).sum(axis=-1)
    out = a[0].copy()
    for row in a[1:]:
        out += row
    return out


def logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """``log sum exp`` over the first axis of ``a (K, ...)``, ``(...)``: the numbers of
    ``logsumexp_last`` of the point-major ``(..., K)`` array, row by row."""
    peak = a[0].copy()
    for row in a[1:]:
        np.maximum(peak, row, out=peak)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    shifted = np.exp(a - peak)
    with np.errstate(divide="ignore"):
        out = np.log(sum_rows(shifted))
    out += peak
    return out
