"""Gaussian mixture regression on time over the available frames (eqs 5-7), frame importance
(eqs 8-10) and precision (Fig. 8)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.model.data import TaskParameters
from workbench.model.gaussian import (
    LOG_2PI,
    log_normalize,
    product_of_gaussians,
    spd_logdet,
    spd_solve_identity,
)
from workbench.model.products import FrameGroups, component_moments, weighted_frame_covariances

FUSIONS = ("components", "frames")
COVARIANCES = ("paper", "moment")


@dataclass(frozen=True)
class Reproduction:
    """A reproduced movement with its flow tube, frame importance and precision.

    Attributes
    ----------
    t : (T,) array
    mean : (T, D) array, ``mu_hat_n``
    covariance : (T, D, D) array, ``Sigma_hat_n``
    weights : (T, K) array, ``phi_i(t_n)`` of eq 7
    importance : (T, P) array, ``F_{n,j}`` of eq 8; 0 for an unobserved frame, rows sum to 1
    log_precision : (T,) array, ``log |Sigma_hat_n^-1|``
    available : (T, P) bool array, the frames used at each step
    """

    t: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray
    weights: np.ndarray
    importance: np.ndarray
    log_precision: np.ndarray
    available: np.ndarray

    @property
    def precision(self) -> np.ndarray:
        """``|Sigma_hat_n^-1|`` (Fig. 8), ``(T,)``; may overflow to inf, use ``log_precision``."""
        with np.errstate(over="ignore"):
            return np.exp(self.log_precision)


def _gaussian_conditioning(mean: np.ndarray, cov: np.ndarray, t: np.ndarray):
    """Condition ``N(mean, cov)`` (``(..., d)``, ``(..., d, d)``) on its first coordinate ``= t``.

    ``t`` broadcasts against ``mean[..., 0]``. Returns the log marginal density of ``t``, the
    conditional mean ``(..., D)`` and the conditional covariance ``(..., D, D)``.
    """
    var_in = cov[..., 0, 0]
    gain = cov[..., 1:, 0] / var_in[..., None]
    residual = t - mean[..., 0]
    log_marginal = -0.5 * (residual**2 / var_in + np.log(var_in) + LOG_2PI)
    cond_mean = mean[..., 1:] + gain * residual[..., None]
    cond_cov = cov[..., 1:, 1:] - gain[..., :, None] * cov[..., None, 0, 1:]
    return log_marginal, cond_mean, cond_cov


def _mix(weights: np.ndarray, means: np.ndarray, covs: np.ndarray, covariance: str):
    """GMR output from component weights ``(..., K)``, conditional means and covariances."""
    mean = np.einsum("...k,...kd->...d", weights, means)
    if covariance == "paper":
        cov = np.einsum("...k,...kde->...de", weights**2, covs)
    else:
        second = covs + np.einsum("...kd,...ke->...kde", means, means)
        cov = np.einsum("...k,...kde->...de", weights, second) - np.einsum(
            "...d,...e->...de", mean, mean
        )
    return mean, cov


def _importance(logdet_cov: np.ndarray, available: np.ndarray) -> np.ndarray:
    """Eq 8 as a softmax of ``-log |Sigma_{n,j}|`` over the observed frames; 0 elsewhere."""
    scores = np.where(available, -logdet_cov, -np.inf)
    importance, _ = log_normalize(scores, axis=-1)
    return np.where(available, importance, 0.0)


def _check_time_block(groups: FrameGroups) -> None:
    """``fusion="frames"`` runs GMR on time inside each frame, so each observed frame must leave
    time alone: ``A[0] = e_0``, ``A[1:, 0] = 0`` and ``b[0] = 0`` (true of the dust task)."""
    d = groups.A.shape[-1]
    e0 = np.eye(d)[0]
    row_ok = np.all(np.isclose(groups.A[..., 0, :], e0), axis=-1)
    column_ok = np.all(np.isclose(groups.A[..., 1:, 0], 0.0), axis=-1)
    offset_ok = np.isclose(groups.b[..., 0], 0.0)
    bad = groups.available & ~(row_ok & column_ok & offset_ok)
    if bad.any():
        j = int(np.argwhere(bad)[0][1])
        raise ValueError(
            f'fusion="frames" needs frames that do not transform time (A[0] = e_0, A[1:, 0] = 0, '
            f'b[0] = 0); frame {j} does. Use fusion="components", which works with any frames'
        )


def reproduce(
    priors: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    t: np.ndarray,
    task: TaskParameters,
    fusion: str = "components",
    covariance: str = "paper",
    reg: float = 0.0,
) -> Reproduction:
    """GMR for a task.

    ``fusion="components"`` (paper): per step and component the product over the available
    frames (eqs 1-2), then GMR on time (eqs 5-7); importance from ``phi_i`` and each observed
    frame's ``A Z^Sigma A^T`` (eqs 8-10).

    ``fusion="frames"`` (pbdlib ``demo_TPGMR01.m``): GMR on time in each frame with its own
    weights ``h_{i,j}``, covariance ``sum h^2 S`` ("paper") or moment-matched
    ``sum h (S + m m^T) - m m^T`` ("moment", pbdlib's choice), ``+ reg * I``; mapped by the output
    block of ``A`` and ``b``, then fused by the product over the available frames. ``weights`` is
    the mean of ``h`` over the available frames; importance is eq 8 on the mapped per-frame
    covariances.

    Parameters
    ----------
    priors : (K,);  means : (P, K, d);  covariances : (P, K, d, d)
    t : (T,);  task : TaskParameters with T steps
    """
    if fusion not in FUSIONS:
        raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
    if covariance not in COVARIANCES:
        raise ValueError(f"covariance must be one of {COVARIANCES}, got {covariance!r}")
    groups = FrameGroups.from_frames(task.A, task.b, task.available)
    if fusion == "frames":
        _check_time_block(groups)
    g = groups.index
    log_prior = np.log(np.maximum(priors, np.finfo(float).tiny))
    if fusion == "components":
        mean, cov = component_moments(groups, means, covariances)  # (U, K, d, d): Sigma_{n,i} of eq 2
        log_marginal, cond_mean, cond_cov = _gaussian_conditioning(mean[g], cov[g], t[:, None])
        phi, _ = log_normalize(log_prior + log_marginal, axis=-1)
        out_mean, out_cov = _mix(phi, cond_mean, cond_cov, covariance)

        per_frame = weighted_frame_covariances(groups, covariances, phi)  # eq 9, (T, P, D, D)
        importance = _importance(spd_logdet(per_frame, "frame covariance (eq 9)"), task.available)
        weights = phi
    else:
        log_marginal, cond_mean, cond_cov = _gaussian_conditioning(
            means, covariances, t[:, None, None]
        )  # (T, P, K), (T, P, K, D), (P, K, D, D)
        h, _ = log_normalize(log_prior + log_marginal, axis=-1)
        local_mean, local_cov = _mix(h, cond_mean, cond_cov[None], covariance)
        local_cov = local_cov + reg * np.eye(local_cov.shape[-1])
        A_out = groups.A[g][..., 1:, 1:]
        frame_mean = np.einsum("npde,npe->npd", A_out, local_mean) + groups.b[g][..., 1:]
        frame_cov = A_out @ local_cov @ np.swapaxes(A_out, -1, -2)
        frame_precision = spd_solve_identity(frame_cov, "frame covariance")
        precision_mean = np.einsum("npde,npe->npd", frame_precision, frame_mean)
        out_mean, precision, _ = product_of_gaussians(
            frame_precision, precision_mean, task.available
        )
        out_cov = spd_solve_identity(precision)
        importance = _importance(spd_logdet(frame_cov), task.available)
        used = task.available.astype(float)
        weights = np.einsum("np,npk->nk", used, h) / used.sum(1, keepdims=True)
    logdet = spd_logdet(out_cov, "GMR covariance")
    finite = (np.all(np.isfinite(x)) for x in (out_mean, logdet, importance))
    if not all(finite):
        raise ValueError(
            "the reproduction is not finite: the task's frames are too far outside the range of the "
            "training data (e.g. a pose of 1e100 m); move the frames closer to where they were demonstrated"
        )
    return Reproduction(
        t=t.copy(),
        mean=out_mean,
        covariance=out_cov,
        weights=weights,
        importance=importance,
        log_precision=-logdet,
        available=task.available.copy(),
    )
