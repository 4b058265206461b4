"""Batched Gaussian algebra: log densities, products of Gaussians in precision form.

Every function works on stacks of matrices (leading batch axes) with ``numpy.linalg``; there are no
Python loops over time steps, components or frames. Per-point quadratic forms use precisions that
were built from Cholesky factors of the few model covariances, never from inverses of per-point
matrices.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from workbench.model.columns import sum_rows

LOG_2PI = float(np.log(2.0 * np.pi))


class CovarianceError(ValueError):
    """A covariance that should be positive definite is not (raise ``reg`` to fix it)."""


def not_positive_definite(what: str) -> CovarianceError:
    """The error for a ``what`` that is not positive definite, saying how to fix it."""
    return CovarianceError(
        f"a {what} is not positive definite; increase the regularisation `reg` "
        "(e.g. to 1e-3) or check the data for repeated or degenerate points"
    )


def cholesky(cov: np.ndarray, what: str = "covariance") -> np.ndarray:
    """Lower Cholesky factors of a stack of SPD matrices ``(..., d, d)``, with a clear error."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError as error:
        raise not_positive_definite(what) from error


def cholesky_logdet(chol: np.ndarray) -> np.ndarray:
    """``log |L L^T|`` from lower Cholesky factors ``(..., d, d)`` -> ``(...)``."""
    return 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)


def inverse_cholesky(cov: np.ndarray, what: str = "covariance") -> tuple[np.ndarray, np.ndarray]:
    """Inverse Cholesky factor ``L^-1`` and log-determinant of a stack of SPD matrices.

    Returns
    -------
    inv_chol : (..., d, d) array with ``cov^-1 = inv_chol.T @ inv_chol``
    logdet : (...) array, ``log |cov|``
    """
    chol = cholesky(cov, what)
    return np.linalg.solve(chol, _identities(cov.shape)), cholesky_logdet(chol)


@lru_cache(maxsize=16)
def identity(d: int) -> np.ndarray:
    """A read-only ``d x d`` identity (kept: ``np.eye`` costs more than the small products using it)."""
    eye = np.eye(d)
    eye.setflags(write=False)
    return eye


@lru_cache(maxsize=32)
def _identities(shape: tuple[int, ...]) -> np.ndarray:
    """A read-only stack of identity matrices of ``shape (..., d, d)`` (kept: EM asks for the same
    one at every iteration)."""
    eye = np.array(np.broadcast_to(np.eye(shape[-1]), shape))
    eye.setflags(write=False)
    return eye


def spd_logdet(matrix: np.ndarray, what: str = "covariance") -> np.ndarray:
    """``log |matrix|`` of a stack of SPD matrices ``(..., d, d)`` -> ``(...)``."""
    from workbench.model.batched import spd_logdets  # batched imports this module

    fast = spd_logdets(matrix)
    return fast if fast is not None else cholesky_logdet(cholesky(matrix, what))


def spd_solve_identity(matrix: np.ndarray, what: str = "precision") -> np.ndarray:
    """``matrix^-1`` of a stack of SPD matrices, through its Cholesky factor (used to turn the
    summed precision of a product of Gaussians into its covariance, eq 2)."""
    inv_chol, _ = inverse_cholesky(matrix, what)
    return np.swapaxes(inv_chol, -1, -2) @ inv_chol


def logsumexp(log_values: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """``log sum exp`` along ``axis``, shifted by the maximum; an all ``-inf`` slice gives ``-inf``."""
    peak = np.max(log_values, axis=axis, keepdims=True)
    if np.isfinite(peak).all():  # every sum is at least 1 (its peak's exp(0)): no log(0)
        out = np.log(np.exp(log_values - peak).sum(axis=axis, keepdims=True)) + peak
        return out if keepdims else np.squeeze(out, axis=axis)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.exp(log_values - peak).sum(axis=axis, keepdims=True)) + peak
    return out if keepdims else np.squeeze(out, axis=axis)


def normalize_rows(log_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weights ``(K, ...)`` normalised over the first axis of ``log_weights (K, ...)`` and the
    log normaliser ``(...)`` (``log_normalize`` over that axis, to rounding), row by row: long
    inner loops (numpy's maximum and sum along a short last axis cost more than the arithmetic).

    Shifted by the peak of each column, the weights are ``exp(a - peak) / sum exp(a - peak)``:
    one exponential per entry, not two. A column of ``-inf`` gives weights NaN and ``-inf``."""
    peak = log_weights[0].copy()
    for row in log_weights[1:]:
        np.maximum(peak, row, out=peak)
    finite = np.isfinite(peak).all()
    if not finite:
        peak = np.where(np.isfinite(peak), peak, 0.0)
    shifted = log_weights - peak
    # exp is 0 below EXP_ZERO whatever the argument, but slow on arguments that underflow
    shifted = np.exp(np.maximum(shifted, EXP_ZERO, out=shifted), out=shifted)
    total = sum_rows(shifted)  # at least 1 (its peak's exp(0)) where the peak is finite
    if finite:
        shifted /= total
        return shifted, np.log(total) + peak
    with np.errstate(divide="ignore", invalid="ignore"):
        shifted /= total
        return shifted, np.log(total) + peak


EXP_ZERO = -746.0
"""``exp(x)`` of every double ``x <= EXP_ZERO`` rounds to 0 (the smallest subnormal is ``exp(-744.44)``)."""


def log_normalize(log_weights: np.ndarray, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Normalise log weights with logsumexp; returns ``(weights, log_normaliser)``."""
    log_norm = logsumexp(log_weights, axis=axis, keepdims=True)
    return np.exp(log_weights - log_norm), np.squeeze(log_norm, axis=axis)


def product_of_gaussians(
    precisions: np.ndarray, precision_means: np.ndarray, available: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Product of Gaussians over the available members (eqs 1-2), in information form.

    Parameters
    ----------
    precisions : (..., P, d, d) array, each member's precision ``Sigma_j^-1``
    precision_means : (..., P, d) array, ``Sigma_j^-1 mu_j``
    available : (..., P) bool array; at least one member must be available in every product

    Returns
    -------
    mean : (..., d) array
    precision : (..., d, d) array, ``sum_j Sigma_j^-1``
    logdet_precision : (...) array
    """
    weight = available.astype(float)
    precision = np.einsum("...p,...pde->...de", weight, precisions)
    information = np.einsum("...p,...pd->...d", weight, precision_means)
    chol = cholesky(precision, "summed precision")
    half = np.linalg.solve(chol, information[..., None])
    mean = np.linalg.solve(np.swapaxes(chol, -1, -2), half)[..., 0]
    return mean, precision, cholesky_logdet(chol)
