"""Each frame's covariances of the components (eq 10) and their weighted sums conditioned on
time (eq 9), for the frame importance of a reproduction (eq 8).

``A_{n,j} Z^Sigma_{i,j} A_{n,j}^T`` per run of equal frames (``FrameGroups``), or per step for
tracked frames; frames that leave time alone (every task the workbench describes) condition each
component once and turn the result by the frame.
"""

from __future__ import annotations

import numpy as np

from workbench.model.batched import (
    ENTRY_MAJOR_DIM,
    spd_dets_of_pivots,
    spd_logdets_of_pivots,
    spd_pivots,
)
from workbench.model.columns import sum_rows
from workbench.model.gaussian import identity, log_normalize
from workbench.model.products import FrameGroups, gemm_rows

__all__ = [
    "frame_importance_given_time", "frame_logdets_given_time", "importance_of_logdets", "time_conditionals",
    "transformed_covariances", "weighted_frame_covariances",
]


def transformed_covariances(groups: FrameGroups, covariances: np.ndarray) -> np.ndarray:
    """``Sigma_{n,i,j} = A_{n,j} Z^Sigma_{i,j} A_{n,j}^T`` (eq 10): ``(U, P, K, d, d)``.

    Per frame one GEMM ``A Z^Sigma`` over all groups and components, then one stacked matmul by
    ``A^T`` per group.
    """
    n_groups, p, d, _ = groups.A.shape
    k = covariances.shape[1]
    stacked = np.ascontiguousarray(covariances.transpose(0, 2, 1, 3)).reshape(p, d, k * d)
    out = np.empty((n_groups, p, k, d, d))
    for j in range(p):
        A = np.ascontiguousarray(groups.A[:, j])
        left = gemm_rows(A.reshape(n_groups * d, d), stacked[j]).reshape(n_groups, d * k, d)
        out[:, j] = (left @ np.swapaxes(A, -1, -2)).reshape(n_groups, d, k, d).transpose(0, 2, 1, 3)
    return out


# Below this many steps per run of equal frames, eq 9 is summed step by step, not per group.
RUNS_PER_STEP_GATHER = 8


def _weighted_group_covariances(
    groups: FrameGroups, covariances: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """``weighted_frame_covariances`` for long runs of equal frames: the conditional covariances
    once per group, gathered to the steps and weighted."""
    frame_cov = transformed_covariances(groups, covariances)  # (U, P, K, d, d)
    conditional = _given_time(frame_cov)
    n_groups, p, k, out_dim, _ = conditional.shape
    n_steps = len(groups.index)
    if n_groups == 1:  # constant frames: one GEMM of the weights by the group's covariances
        flat = conditional[0].reshape(p, k, out_dim * out_dim)
        if weights.ndim == 2:
            mixed = weights @ flat.transpose(1, 0, 2).reshape(k, p * out_dim * out_dim)
        else:  # one mixture per frame: one GEMM per frame, (P, T, K) @ (P, K, D D)
            mixed = np.swapaxes(np.swapaxes(weights, 0, 1) @ flat, 0, 1)
        return mixed.reshape(n_steps, p, out_dim, out_dim)
    flat = conditional.reshape(n_groups, p, k, out_dim * out_dim)[groups.index]
    per_frame = weights[:, None, None, :] if weights.ndim == 2 else weights[:, :, None, :]
    return (per_frame @ flat).reshape(n_steps, p, out_dim, out_dim)


def weighted_frame_covariances(
    groups: FrameGroups, covariances: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """``sum_i phi_{n,i} Sigma^out_{n,i,j}`` (eq 9): each frame's ``A Z^Sigma A^T`` conditioned on
    time (its output block given the time coordinate), weighted by ``weights (T, K)``.

    The conditional is ``S_oo - S_o0 S_0o / S_00``; its first term is linear in ``Z^Sigma``, so
    its weighted sum is ``A_o (sum_i phi_i Z^Sigma_i) A_o^T``, one GEMM and two stacked matmuls
    per frame; the second needs only ``Z^Sigma_i a_0`` (``a_0`` the time row of ``A``).
    ``weights`` may also be ``(T, P, K)``: one mixture per frame (evidence-weighted, see
    ``reproduction._evidence_weights``).

    Returns
    -------
    (T, P, D, D) array, ``D = d - 1``
    """
    n_groups, p, d, _ = groups.A.shape
    k = covariances.shape[1]
    if weights.ndim == 3 and weights.shape[1] == 1:  # one mixture shared by every frame
        weights = weights[:, 0]
    if n_groups * RUNS_PER_STEP_GATHER < len(groups.index):
        return _weighted_group_covariances(groups, covariances, weights)
    steps = groups.A if n_groups == len(groups.index) else groups.A[groups.index]
    out = np.empty((len(steps), p, d - 1, d - 1))
    if _leaves_time_alone(steps):
        return _turned_conditionals(steps, covariances, weights, out)
    for j in range(p):
        w = weights if weights.ndim == 2 else np.ascontiguousarray(weights[:, j])
        A = steps[:, j]
        output_rows = A[:, 1:]  # (T, D, d)
        mixed = (w @ covariances[j].reshape(k, d * d)).reshape(-1, d, d)
        linear = output_rows @ mixed @ np.swapaxes(output_rows, -1, -2)
        time_row = A[:, 0]  # (T, d)
        spread = (time_row @ covariances[j].transpose(1, 0, 2).reshape(d, k * d)).reshape(-1, k, d)
        time_variance = (spread * time_row[:, None, :]).sum(-1)  # (T, K), S_00
        cross = output_rows @ np.swapaxes(spread, 1, 2)  # (T, D, K), S_o0
        out[:, j] = linear - (cross * (w / time_variance)[:, None, :]) @ np.swapaxes(cross, 1, 2)
    return out


def _given_time(cov: np.ndarray) -> np.ndarray:
    """The output block of covariances ``(..., d, d)`` given coordinate 0 (time):
    ``S_oo - S_o0 S_0o / S_00``, ``(..., d - 1, d - 1)``."""
    return cov[..., 1:, 1:] - cov[..., 1:, :1] @ cov[..., :1, 1:] / cov[..., :1, :1]


def _leaves_time_alone(A: np.ndarray) -> bool:
    """Whether every frame ``A (..., d, d)`` maps time to itself (``A[0] = A[:, 0] = e_0``: the
    frames of every task the workbench describes, unobserved ones being the identity)."""
    e0 = identity(A.shape[-1])[0]
    return bool((A[..., 0, :] == e0).all() and (A[..., :, 0] == e0).all())


def _turned_conditionals(
    A: np.ndarray, covariances: np.ndarray, weights: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """Eq 9 for frames ``A (T, P, d, d)`` that leave time alone, ``A = blockdiag(1, M)``: then
    ``S_00 = Z_00``, ``S_o0 = M Z_o0`` and ``S_oo = M Z_oo M^T``, so the conditional is
    ``M (Z_oo - Z_o0 Z_0o / Z_00) M^T``, the component's own conditional turned by ``M``, and the
    weighted sum is ``M (sum_i w_i C_i) M^T``: one GEMM and two stacked ``D x D`` matmuls per frame."""
    p, k, d, _ = covariances.shape
    conditional = _given_time(covariances)  # (P, K, D, D)
    for j in range(p):
        w = weights if weights.ndim == 2 else np.ascontiguousarray(weights[:, j])
        mixed = (w @ conditional[j].reshape(k, (d - 1) ** 2)).reshape(-1, d - 1, d - 1)
        turn = np.ascontiguousarray(A[:, j, 1:, 1:])
        if np.all(turn == np.eye(d - 1)):  # a fixed base frame: nothing to turn
            out[:, j] = mixed
        else:
            out[:, j] = turn @ mixed @ np.swapaxes(turn, -1, -2)
    return out


def time_conditionals(covariances: np.ndarray) -> np.ndarray:
    """Each component's output covariance given time, ``(P, K, D, D)`` (``_given_time``; a model
    may keep it: it is the same for every reproduction)."""
    return _given_time(covariances)


def frame_logdets_given_time(
    groups: FrameGroups, covariances: np.ndarray, weights: np.ndarray, out_cov: np.ndarray,
    conditionals: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """``log |Sigma_{n,j}|`` of eq 9 ``(T, P)`` and ``log |Sigma_hat_n|`` of the GMR covariances
    ``out_cov (T, D, D)`` ``(T,)``, in one entry-major factorisation, without forming eq 9 per step;
    None where this is not the way (frames that transform time, large ``D``, or a matrix that is
    not finite or positive definite: the caller then takes the general path, with its errors).

    For frames that leave time alone, ``A = blockdiag(1, M)``, eq 9 is ``M (sum_i w_i C_ij) M^T``
    with ``C_ij`` the component's own conditional given time (``_turned_conditionals``), so
    ``log |Sigma_{n,j}| = log |sum_i w_{n,i} C_ij| + 2 log |det M_{n,j}|``: the sums are one
    stacked GEMM of the model's conditionals, whatever the frames, and ``log |det M|`` is taken
    once per group (``FrameGroups.log_abs_det``: 0 for a rigid frame).
    ``weights`` is ``(T, K)``, or ``(T, P, K)`` (one mixture per frame); ``conditionals`` is
    ``time_conditionals(covariances)`` if the caller keeps it.
    """
    pivots = _eq9_pivots(groups, covariances, weights, out_cov, conditionals)
    return None if pivots is None else _frame_logdets(pivots, groups, covariances.shape[0])


def _frame_logdets(
    pivots: list[np.ndarray], groups: FrameGroups, p: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """``log |Sigma_{n,j}|`` ``(T, P)`` and ``log |Sigma_hat_n|`` ``(T,)`` from ``_eq9_pivots``
    (``p`` frames), or None where a log-determinant is not finite."""
    logdets = spd_logdets_of_pivots(pivots)
    if logdets is None:
        return None
    logdets = logdets.reshape(p + 1, -1)
    frames = logdets[:p].T
    if not groups.rigid.all():  # log |det M| = log |det A| for A = blockdiag(1, M)
        frames = frames + 2.0 * groups.log_abs_det[groups.index]
    return frames, logdets[p]


def frame_importance_given_time(
    groups: FrameGroups, covariances: np.ndarray, weights: np.ndarray, out_cov: np.ndarray,
    available: np.ndarray, conditionals: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Eq 8's importance ``(T, P)`` (0 where ``available (T, P)`` is False) and ``log |Sigma_hat_n|``
    ``(T,)``, as ``frame_logdets_given_time`` gives them, with the importance straight from the
    determinants, ``|Sigma_{n,j}|^-1 / sum_{k in V_n} |Sigma_{n,k}|^-1`` (no logarithm or
    exponential per frame and step) while they lie in ``batched.DET_RANGE``; None as there."""
    pivots = _eq9_pivots(groups, covariances, weights, out_cov, conditionals)
    if pivots is None:
        return None
    p, n_steps = covariances.shape[0], out_cov.shape[0]
    dets = spd_dets_of_pivots(pivots)
    if dets is None:  # beyond the range of doubles' inverses: through the logarithms
        logdets = _frame_logdets(pivots, groups, p)
        return None if logdets is None else (importance_of_logdets(logdets[0], available), logdets[1])
    dets = dets.reshape(p + 1, n_steps)
    inverse = 1.0 / dets[:p]  # (P, T), |sum_i w_i C_ij|^-1
    if not groups.rigid.all():  # |Sigma_{n,j}| = |det M|^2 |sum_i w_i C_ij|
        inverse = inverse * np.exp(-2.0 * groups.log_abs_det[groups.index].T)
    if not available.all():
        inverse = inverse * available.T
    return np.ascontiguousarray((inverse / sum_rows(inverse)).T), np.log(dets[p])


def importance_of_logdets(logdets: np.ndarray, available: np.ndarray) -> np.ndarray:
    """Eq 8 as a softmax of ``-log |Sigma_{n,j}|`` ``(T, P)`` over the observed frames
    (``available (T, P)``), 0 elsewhere."""
    if available.all():
        return log_normalize(-logdets, axis=-1)[0]
    scores = np.where(available, -logdets, -np.inf)
    importance, _ = log_normalize(scores, axis=-1)
    return np.where(available, importance, 0.0)


def _eq9_pivots(groups, covariances, weights, out_cov, conditionals) -> list[np.ndarray] | None:
    """The ``L D L^T`` pivots of ``sum_i w_{n,i} C_ij`` ``(P T)`` and of ``out_cov`` ``(T)``,
    each ``((P + 1) T,)``, or None (``frame_logdets_given_time``)."""
    p, k, d, _ = covariances.shape
    out_dim = d - 1
    if out_dim > ENTRY_MAJOR_DIM or not _leaves_time_alone(groups.A):
        return None
    n_steps, size = out_cov.shape[0], out_dim * out_dim
    if conditionals is None:
        conditionals = _given_time(covariances)
    conditional = conditionals.reshape(p, k, size)
    if weights.ndim == 3 and weights.shape[1] == 1:
        weights = weights[:, 0]
    entries = np.empty((size, p + 1, n_steps))  # [entry, frame | GMR, step]: long contiguous rows
    if weights.ndim == 2:  # one GEMM: [(entry, frame), step]
        mixed = conditional.transpose(2, 0, 1).reshape(size * p, k) @ weights.T
        entries[:, :p] = mixed.reshape(size, p, n_steps)
    else:  # one mixture per frame: a GEMM per frame
        mixed = np.swapaxes(conditional, 1, 2) @ weights.transpose(1, 2, 0)  # (P, entry, T)
        entries[:, :p] = mixed.transpose(1, 0, 2)
    entries[:, p] = out_cov.reshape(n_steps, size).T
    return spd_pivots(entries.reshape(out_dim, out_dim, (p + 1) * n_steps))
