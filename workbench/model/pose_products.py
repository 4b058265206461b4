"""Frames observed with an uncertain pose (issue 23): ``pose_covariance`` in the reproduction.

A frame whose origin is known only to ``C_{n,j}`` (the covariance of the origin's position in
global coordinates, ``TaskParameters.pose_covariance``) maps a local point ``x ~ N(Z^mu, Z^Sigma)``
to ``A x + b + delta``, ``delta ~ N(0, C)``, so its global Gaussian is ``N(A Z^mu + b, A Z^Sigma
A^T + C)``. Eqs 1-2 (the products), 9-10 (the frame covariances of the importance) and the
per-frame GMR of ``fusion="frames"`` use that covariance; with ``C = 0`` they are the paper's.
Only tasks that carry a pose covariance come here (the paper's path is untouched): the products
are formed per step, since ``C`` changes at every step of a gap (each frame's covariances are
factorised once per run of steps with the same ``A`` and ``C``: a frame held still or known exactly
costs one factorisation, not one per step).
"""

from __future__ import annotations

import numpy as np

from workbench.model.gaussian import inverse_cholesky
from workbench.model.products import FrameGroups


def pose_component_moments(
    A: np.ndarray, b: np.ndarray, available: np.ndarray, pose_covariance: np.ndarray,
    means: np.ndarray, covariances: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 2 per step with uncertain origins: mean ``(T, K, d)`` and covariance ``(T, K, d, d)`` of
    ``prod_{j in V_n} N(A_nj Z^mu_ij + b_nj, A_nj Z^Sigma_ij A_nj^T + C_nj)``.

    ``A (T, P, d, d)``, ``b (T, P, d)``, ``available (T, P)``, ``pose_covariance (T, P, d, d)``,
    ``means (P, K, d)``, ``covariances (P, K, d, d)``.
    """
    d = A.shape[-1]
    A = np.where(available[..., None, None], A, np.eye(d))  # (T, P, d, d)
    b = np.where(available[..., None], b, 0.0)[:, :, None]  # (T, P, 1, d)
    mean = (A[:, :, None] @ means[None, ..., None])[..., 0] + b  # (T, P, K, d)
    precision = _frame_precisions(A, pose_covariance, covariances) * available[:, :, None, None, None]
    summed = precision.sum(1)  # (T, K, d, d)
    information = (precision @ mean[..., None]).sum(1)
    factor_inverse, _ = inverse_cholesky(summed, "summed precision")
    covariance = np.swapaxes(factor_inverse, -1, -2) @ factor_inverse
    return (covariance @ information)[..., 0], covariance


def _frame_precisions(A: np.ndarray, pose_covariance: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """``(A Z^Sigma A^T + C)^-1`` per step, frame and component ``(T, P, K, d, d)``, factorised once
    per run of steps with the same ``(A, C)`` in a frame: a frame held still, or known exactly,
    repeats them step after step (the same arithmetic per matrix, so the result is the one of
    factorising each)."""
    T, P, d, _ = A.shape
    rows = np.concatenate([A.reshape(T, P, -1), pose_covariance.reshape(T, P, -1)], axis=-1)
    precision = np.empty((T, P, covariances.shape[1], d, d))
    for j in range(P):
        start = np.r_[True, np.any(rows[1:, j] != rows[:-1, j], axis=1)]  # a run begins
        first, index = np.flatnonzero(start), np.cumsum(start) - 1
        Aj = A[first, j][:, None]  # (R, 1, d, d)
        cov = Aj @ covariances[j][None] @ np.swapaxes(Aj, -1, -2) + pose_covariance[first, j][:, None]
        inv_chol, _ = inverse_cholesky(cov, "frame covariance A Z^Sigma A^T + pose_covariance")
        precision[:, j] = (np.swapaxes(inv_chol, -1, -2) @ inv_chol)[index]
    return precision


def output_pose_covariance(pose_covariance: np.ndarray, inputs: tuple[int, ...], outputs: tuple[int, ...]):
    """The output block ``(T, P, D, D)`` of a pose covariance, checked zero on the inputs: then the
    conditional of ``S + C`` given the inputs is the conditional of ``S`` plus that block."""
    on_inputs = pose_covariance[..., list(inputs), :]
    if np.any(on_inputs != 0.0):
        raise ValueError(
            f"the pose covariance has a part on the input coordinates {inputs}; condition on time "
            "(input_dims=(0,)) or use fusion=\"components\" with inputs other than the frames' positions"
        )
    return pose_covariance[..., list(outputs), :][..., list(outputs)]


def frame_covariances_with_pose(
    groups: FrameGroups, covariances: np.ndarray, pose_covariance: np.ndarray
) -> np.ndarray:
    """Eq 10 per step with the pose covariance added: ``A Z^Sigma A^T + C``, ``(T, P, K, d, d)``."""
    from workbench.model.frame_covariances import transformed_covariances

    return transformed_covariances(groups, covariances)[groups.index] + pose_covariance[:, :, None]
