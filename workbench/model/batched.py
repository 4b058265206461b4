"""Cholesky factors, triangular solves and quadratic forms of many small SPD matrices at once.

The matrices are held entry-major: ``matrix[r, c]`` is the ``(r, c)`` entry of every matrix in the
batch, an array of the batch's shape (a strided view is fine). Each step of the algorithms is then
one numpy operation over the whole batch, so a factorisation of ``M`` matrices of size ``d`` costs
``O(d^3)`` vector operations of length ``M`` instead of ``M`` LAPACK calls (``np.linalg.cholesky``
on a stack of 5 x 5 matrices spends most of its time per matrix, not in arithmetic), and
``scipy.linalg.solve_triangular`` does not batch at all.
"""

from __future__ import annotations

import numpy as np

from workbench.model.gaussian import CovarianceError, not_positive_definite


def cholesky_entries(matrix: np.ndarray, what: str = "summed precision") -> np.ndarray:
    """Lower Cholesky factors of a batch of SPD matrices.

    Parameters
    ----------
    matrix : (d, d, *batch) array, entry-major (only the lower triangle is read)

    Returns
    -------
    (d, d, *batch) array ``L`` with ``matrix = L L^T``, zero above the diagonal.
    """
    d = matrix.shape[0]
    factor = np.zeros(matrix.shape)
    # A matrix whose pivot is not positive gets a NaN (or 0, or inf) diagonal entry there; the
    # pivots are checked once at the end (the other matrices' entries are not affected).
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for j in range(d):
            pivot = matrix[j, j].copy()
            for k in range(j):
                pivot -= factor[j, k] * factor[j, k]
            diagonal = factor[j, j]
            np.sqrt(pivot, out=diagonal)
            inverse_pivot = 1.0 / diagonal
            for i in range(j + 1, d):
                row = matrix[i, j].copy()
                for k in range(j):
                    row -= factor[i, k] * factor[j, k]
                np.multiply(row, inverse_pivot, out=factor[i, j])
    diagonal = np.diagonal(factor, axis1=0, axis2=1)
    if not np.all((diagonal > 0.0) & (diagonal < np.inf)):
        raise not_positive_definite(what)
    return factor


ENTRY_MAJOR_BATCH = 64
"""From this many matrices on (of size at most :data:`ENTRY_MAJOR_DIM`), :func:`spd_logdets`
factorises entry-major: about 2.5x faster than ``np.linalg.cholesky`` on 800 4 x 4 matrices."""
ENTRY_MAJOR_DIM = 8


def spd_logdets(matrix: np.ndarray) -> np.ndarray | None:
    """``log |matrix|`` of a stack ``(..., d, d)`` of SPD matrices through entry-major Cholesky
    factors, or None where that is not the fast way (few or large matrices) or cannot answer (a
    matrix that is not finite or not positive definite): the caller then takes its own path,
    with its own error message."""
    if matrix.ndim < 3:
        return None
    logdets = spd_logdets_of(matrix)
    return None if logdets is None else logdets[0]


def spd_logdets_of(*stacks: np.ndarray) -> list[np.ndarray] | None:
    """:func:`spd_logdets` of several stacks ``(..., d, d)`` of one ``d`` at once (one
    factorisation of all their matrices: its cost is mostly per numpy operation, not per
    matrix), or None if :func:`spd_logdets` would give None for all of them together."""
    d = stacks[0].shape[-1]
    flat = [np.reshape(stack, (-1, d, d)) for stack in stacks]
    sizes = [len(matrices) for matrices in flat]
    if d > ENTRY_MAJOR_DIM or sum(sizes) < ENTRY_MAJOR_BATCH:
        return None
    entries = np.empty((d, d, sum(sizes)))  # contiguous: each operation runs on one long vector
    ends = np.cumsum(sizes)
    for matrices, end, size in zip(flat, ends, sizes, strict=True):
        entries[:, :, end - size : end] = matrices.transpose(1, 2, 0)
    if not np.all(np.isfinite(entries)):
        return None
    try:
        logdets = logdet_entries(cholesky_entries(entries))
    except CovarianceError:
        return None
    return [logdets[end - size : end].reshape(stack.shape[:-2])
            for stack, end, size in zip(stacks, ends, sizes, strict=True)]


def logdet_entries(factor: np.ndarray) -> np.ndarray:
    """``log |L L^T|`` from entry-major lower factors ``(d, d, *batch)`` -> ``batch``."""
    return 2.0 * np.log(np.diagonal(factor, axis1=0, axis2=1)).sum(-1)


def solve_lower(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``L^-1 rhs`` by forward substitution: ``factor (d, d, *batch)``, ``rhs (d, *batch)``."""
    d = factor.shape[0]
    out = np.empty(np.broadcast_shapes(rhs.shape, factor.shape[1:]))
    for i in range(d):
        row = rhs[i].copy()
        for k in range(i):
            row -= factor[i, k] * out[k]
        out[i] = row / factor[i, i]
    return out


def solve_upper_transposed(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``L^-T rhs`` by back substitution: ``factor (d, d, *batch)``, ``rhs (d, *batch)``."""
    d = factor.shape[0]
    out = np.empty(np.broadcast_shapes(rhs.shape, factor.shape[1:]))
    for i in reversed(range(d)):
        row = rhs[i].copy()
        for k in range(i + 1, d):
            row -= factor[k, i] * out[k]
        out[i] = row / factor[i, i]
    return out


def quadratic_lower(factor: np.ndarray, diff: np.ndarray) -> np.ndarray:
    """``diff^T L L^T diff = |L^T diff|^2``: ``factor (d, d, *batch)``, ``diff (d, *batch)``."""
    d = factor.shape[0]
    total = np.zeros(np.broadcast_shapes(diff.shape[1:], factor.shape[2:]))
    for k in range(d):
        projected = factor[k, k] * diff[k]
        for r in range(k + 1, d):
            projected += factor[r, k] * diff[r]
        total += projected * projected
    return total


def inverse_from_factor(factor: np.ndarray) -> np.ndarray:
    """``(L L^T)^-1 = L^-T L^-1`` from entry-major lower factors ``(d, d, *batch)``, same layout."""
    d = factor.shape[0]
    inverse_factor = np.zeros(factor.shape)  # L^-1, lower triangular
    for i in range(d):
        inverse_pivot = 1.0 / factor[i, i]
        inverse_factor[i, i] = inverse_pivot
        for j in range(i):
            total = factor[i, j] * inverse_factor[j, j]
            for k in range(j + 1, i):
                total += factor[i, k] * inverse_factor[k, j]
            inverse_factor[i, j] = -total * inverse_pivot
    out = np.empty(factor.shape)
    for r in range(d):
        for c in range(r + 1):
            total = inverse_factor[r, r] * inverse_factor[r, c]
            for k in range(r + 1, d):
                total += inverse_factor[k, r] * inverse_factor[k, c]
            out[r, c] = out[c, r] = total
    return out


_TINY = float(np.finfo(float).tiny)


def spd_logdets_entries(matrix: np.ndarray) -> np.ndarray | None:
    """``log |matrix|`` of a batch of symmetric matrices held entry-major ``(d, d, *batch)`` (only
    the lower triangle is read), or None if one of them is not finite or not positive definite.

    Symmetric Gaussian elimination without pivoting, ``matrix = L D L^T``: the pivots ``D_k`` are
    the squared diagonal of the Cholesky factor (its recurrences without the square roots), a
    matrix is positive definite exactly when every pivot is positive, and ``log |matrix|`` is
    ``log prod_k D_k`` (``sum_k log D_k`` where the product leaves the range of doubles).
    """
    pivots = spd_pivots(matrix)
    return None if pivots is None else spd_logdets_of_pivots(pivots)


def spd_logdets_of_pivots(pivots: list[np.ndarray]) -> np.ndarray | None:
    """``log |matrix|`` from ``spd_pivots``, or None where it is not finite."""
    determinant = spd_dets_of_pivots(pivots)
    if determinant is not None:
        return np.log(determinant)
    with np.errstate(divide="ignore", over="ignore"):
        total = sum(np.log(pivot) for pivot in pivots)
    return total if np.isfinite(total).all() else None


def spd_dets_of_pivots(pivots: list[np.ndarray]) -> np.ndarray | None:
    """``|matrix| = prod_k D_k`` from ``spd_pivots``, or None where a product leaves
    ``[DET_RANGE[0], DET_RANGE[1]]`` (its inverse and sums of a few of them stay finite)."""
    determinant = pivots[0]
    with np.errstate(over="ignore", under="ignore"):
        for pivot in pivots[1:]:
            determinant = determinant * pivot
    low, high = DET_RANGE
    return determinant if ((determinant > low) & (determinant < high)).all() else None


DET_RANGE = (1e-290, 1e290)


def spd_pivots(matrix: np.ndarray) -> list[np.ndarray] | None:
    """The pivots ``D_k`` of ``matrix = L D L^T`` (``spd_logdets_entries``), each of the batch's
    shape, or None if a matrix is not finite or not positive definite."""
    d = matrix.shape[0]
    lower = {(i, j): matrix[i, j] for i in range(d) for j in range(i + 1)}  # views, not modified
    pivots = []
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        for k in range(d):
            pivot = lower[k, k]
            pivots.append(pivot)
            for i in range(k + 1, d):
                ratio = lower[i, k] / pivot
                for j in range(k + 1, i + 1):
                    lower[i, j] = lower[i, j] - ratio * lower[j, k]
        smallest = pivots[0]
        for pivot in pivots[1:]:
            smallest = np.minimum(smallest, pivot)
        finite = np.isfinite(lower[d - 1, d - 1]).all()  # NaN and inf reach the last pivot
    return pivots if finite and (smallest > 0.0).all() else None
