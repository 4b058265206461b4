"""EM's E-step on component-major arrays: ``log N_{n,i}`` as ``(K, N)`` rows, and eq 3 from them.

Every element gets the operations it got in the point-major ``(N, K)`` layout, in the same order,
so the numbers are the same bit for bit; but with few components each operation now runs along
the ``N`` points of a row (long inner loops) instead of along the ``K`` entries of a point. The
responsibilities are returned point-major, ``(N, K)``, as the M-step reads them.
"""

from __future__ import annotations

import numpy as np

from workbench.model.chunks import chunk_slices, points_per_chunk
from workbench.model.columns import logsumexp_rows
from workbench.model.gaussian import LOG_2PI, inverse_cholesky
from workbench.model.training import TrainingSet

_TINY = float(np.finfo(float).tiny)


def frame_log_densities(training: TrainingSet, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """``sum_{j in V_n} log N(A_nj^-1 (xi_n - b_nj) | Z^mu_ij, Z^Sigma_ij)`` (the ``"frames"``
    E-step): ``(K, N)``, in chunks of points so that the temporaries do not grow with N.

    The quadratic forms are expanded around each frame's centre, so that they are two matrix
    products over the points (``(P, n, d d) @ (P, d d, K)`` and ``(P, n, d) @ (P, d, K)``, as
    before) instead of ``N P K`` small solves; their ``(P, n, K)`` results are then read into
    ``(P, K, n)`` rows.
    """
    n_points = training.n_points
    n_frames, k, d = means.shape
    out = np.empty((k, n_points))
    inv_chol, logdet = inverse_cholesky(covs, "local covariance Z^Sigma")
    precision = np.swapaxes(inv_chol, -1, -2) @ inv_chol  # (P, K, d, d)
    centred_means = means - training.centre[:, None, :]
    weighted_means = (precision @ centred_means[..., None])[..., 0]
    flat_precision = np.swapaxes(precision.reshape(n_frames, k, d * d), 1, 2)  # (P, d d, K)
    cross_means = np.swapaxes(weighted_means, 1, 2)  # (P, d, K)
    constant = (centred_means * weighted_means).sum(-1) + logdet + d * LOG_2PI  # (P, K)
    seen = None if training.all_observed else training.available.T.astype(float)  # (P, N)
    for part in chunk_slices(n_points, points_per_chunk(k, n_frames, d)):
        quad = training.outer_products(part) @ flat_precision  # (P, n, K)
        cross = training.centred[:, part] @ cross_means
        np.subtract(quad, np.multiply(cross, 2.0, out=cross), out=quad)
        rows = np.ascontiguousarray(quad.transpose(0, 2, 1))  # (P, K, n): copied, then long rows
        rows += constant[:, :, None]
        rows *= -0.5
        if seen is not None:  # every frame seen: the sum over the frames without the weights of 1
            np.multiply(seen[:, None, part], rows, out=rows)
        out[:, part] = rows.sum(0)
    return out


def responsibilities(
    log_components: np.ndarray, priors: np.ndarray, gamma_needed: bool = True
) -> tuple[np.ndarray | None, float]:
    """Eq 3 from ``log N_{n,i}`` rows ``(K, N)`` (overwritten): the responsibilities ``gamma``
    ``(N, K)`` (C order; None unless ``gamma_needed``) and the mean log-likelihood per point."""
    joint = log_components
    joint += np.log(np.maximum(priors, _TINY))[:, None]
    log_norm = logsumexp_rows(joint)  # (N,)
    log_likelihood = float(log_norm.mean())
    if not gamma_needed:
        return None, log_likelihood
    joint -= log_norm
    gamma = np.empty(joint.shape[::-1])
    np.exp(joint, out=gamma.T)
    return gamma, log_likelihood
