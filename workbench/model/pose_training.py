"""Training on frames with an estimated pose (issue 23): EM with the frame's origin latent.

A point ``xi_n`` seen through frame ``j`` whose origin is known only to ``C_nj`` (its
``pose_covariance``) has the local coordinates ``x_n = A^-1 (xi_n - b_hat) = z_n - A^-1 delta_n``,
``z_n`` the local point the true pose would give and ``delta_n ~ N(0, C_nj)``. With
``z_n ~ N(mu_ij, Sigma_ij)`` under component ``i``, ``x_n ~ N(mu_ij, Sigma_ij + T_n)``,
``T_n = A^-1 C_nj A^-T`` (the pose covariance in local coordinates). EM with ``z_n`` latent
(Bovy, Hogg and Roweis 2011, "extreme deconvolution"):

- E-step: the component densities use ``Sigma_ij + T_n`` (in global coordinates ``A Sigma A^T +
  C``, the same as the reproduction), and ``z_n`` has the posterior mean and covariance
  ``y_n = mu + W_n (x_n - mu)``, ``B_n = (I - W_n) Sigma``, ``W_n = Sigma (Sigma + T_n)^-1``;
- M-step: ``mu' = sum gamma y / sum gamma``, ``Sigma' = sum gamma ((y - mu')(y - mu')^T + B) /
  sum gamma`` over ``W_j``.

``W_n`` is how well the point is known: ``I`` where the pose is exact (``y = x``, ``B = 0``: the
paper's eq 4), ``0`` where it is unknown (``y = mu``, ``B = Sigma``: the point only repeats the
current estimate, it has no say). The core computes eq 4 on every point (with its low-evidence
widening and ``reg``, both additive); ``deconvolve`` adds the difference the latent points make,
only on the points with a pose covariance, so a training set without one is eq 4 bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.model.data import Demonstration
from workbench.model.gaussian import LOG_2PI, inverse_cholesky
from workbench.model.pose_products import pose_component_moments


@dataclass(frozen=True)
class PosePoints:
    """The training points seen through a frame with an uncertain origin.

    Attributes
    ----------
    rows : (M,) int array, the points (rows of the stacked data) with a pose covariance
    A, b : (M, P, d, d), (M, P, d) arrays, their frames;  available : (M, P) bool array
    pose : (M, P, d, d) array, ``C`` in global coordinates;  local : (M, P, d, d) array, ``T_n``
    """

    rows: np.ndarray
    A: np.ndarray
    b: np.ndarray
    available: np.ndarray
    pose: np.ndarray
    local: np.ndarray

    @classmethod
    def of(cls, demos: Sequence[Demonstration] | Demonstration) -> PosePoints | None:
        """None when no demonstration carries a pose covariance."""
        demos = [demos] if isinstance(demos, Demonstration) else list(demos)
        if all(getattr(demo, "pose_covariance", None) is None for demo in demos):
            return None
        parts, rows, start = [], [], 0
        for demo in demos:
            if demo.pose_covariance is not None:
                uncertain = np.flatnonzero(np.any(demo.pose_covariance != 0.0, axis=(1, 2, 3)))
                parts.append((demo, uncertain))
                rows.append(start + uncertain)
            start += demo.n_steps
        A = np.concatenate([demo.A[index] for demo, index in parts])
        b = np.concatenate([demo.b[index] for demo, index in parts])
        available = np.concatenate([demo.available[index] for demo, index in parts])
        pose = np.concatenate([demo.pose_covariance[index] for demo, index in parts])
        d = A.shape[-1]
        inverse = np.linalg.inv(np.where(available[..., None, None], A, np.eye(d)))
        local = inverse @ pose @ np.swapaxes(inverse, -1, -2)
        return cls(np.concatenate(rows), A, b, available, pose, local)


def log_components(
    pose: PosePoints, data: np.ndarray, means: np.ndarray, covariances: np.ndarray, e_step: str
) -> np.ndarray:
    """``log N_{n,i}`` ``(M, K)`` of the uncertain points with ``Sigma + T_n``: the product over
    the observed frames (``e_step="paper"``) or the sum of the frames' local log densities."""
    x = data[pose.rows]
    if e_step == "paper":
        mean, cov = pose_component_moments(pose.A, pose.b, pose.available, pose.pose, means, covariances)
        return _log_density(x[:, None, :], mean, cov)
    d = x.shape[-1]
    inverse = np.linalg.inv(np.where(pose.available[..., None, None], pose.A, np.eye(d)))
    local = (inverse @ (x[:, None, :] - pose.b)[..., None])[..., 0]  # (M, P, d)
    cov = covariances[None] + pose.local[:, :, None]  # (M, P, K, d, d)
    per_frame = _log_density(local[:, :, None, :], means[None], cov)  # (M, P, K)
    return (per_frame * pose.available[..., None]).sum(1)


def _log_density(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``log N(x; mean, cov)`` over broadcast leading axes."""
    inv_chol, logdet = inverse_cholesky(cov, "covariance Sigma + pose covariance")
    z = (inv_chol @ (x - mean)[..., None])[..., 0]
    return -0.5 * ((z * z).sum(-1) + logdet + x.shape[-1] * LOG_2PI)


def deconvolve(
    pose: PosePoints, centred: np.ndarray, centre: np.ndarray, gamma: np.ndarray,
    current: tuple[np.ndarray, np.ndarray], estimate: tuple[np.ndarray, np.ndarray],
    available: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The M-step's means and covariances ``estimate`` (eq 4 on every point) with the uncertain
    points replaced by their latent posteriors under the ``current`` parameters (module docstring).

    ``centred (P, N, d)`` are the local coordinates less ``centre (P, d)`` (``TrainingSet``), ``gamma
    (N, K)``, ``available (N, P)``; ``current`` and ``estimate`` are ``(means (P, K, d),
    covariances (P, K, d, d))``. Returns the corrected ``(means, covariances)``.
    """
    mu, sigma = current
    means, covs = np.array(estimate[0]), np.array(estimate[1])
    for j in range(means.shape[0]):
        seen = pose.available[:, j] & np.any(pose.local[:, j] != 0.0, axis=(1, 2))
        if not seen.any():
            continue
        rows = pose.rows[seen]
        weight = gamma[rows]  # (m, K)
        total = (gamma * available[:, j : j + 1]).sum(0)  # (K,), sum over W_j
        x = centred[j, rows] + centre[j]  # (m, d)
        gain = sigma[j][None] @ np.linalg.inv(sigma[j][None] + pose.local[seen, j][:, None])  # (m, K, d, d)
        y = mu[j][None] + (gain @ (x[:, None, :] - mu[j][None])[..., None])[..., 0]  # (m, K, d)
        spread = sigma[j][None] - gain @ sigma[j][None]  # B_n
        share = weight / np.maximum(total, np.finfo(float).tiny)  # gamma / sum gamma
        shift = np.einsum("mk,mkd->kd", share, y - x[:, None, :])
        old_mean = means[j]
        new_mean = old_mean + shift
        # second moments about the old mean: replace x x^T by y y^T + B on these points
        dx, dy = x[:, None, :] - old_mean[None], y - old_mean[None]
        moment = np.einsum("mk,mkd,mke->kde", share, dy, dy) - np.einsum("mk,mkd,mke->kde", share, dx, dx)
        moment += np.einsum("mk,mkde->kde", share, spread)
        covs[j] = covs[j] + moment - shift[:, :, None] * shift[:, None, :]
        means[j] = new_mean
    return means, covs
