"""What the model knows of each frame: the weighted statistics of eq 4 and their evidence.

"No evidence, no say": a component's Gaussian in frame ``j`` is estimated from the points where
frame ``j`` was observed, weighted by the responsibilities. Their total weight is the evidence
``n_ij``. With plenty of it (``n_ij >= min_evidence``) the estimate is exactly eq 4; with less, the
covariance is widened so that its precision falls to 0 with ``n_ij`` (notes/MODEL.md).
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from workbench.model.chunks import chunk_slices, points_per_chunk, statistics_points_per_chunk

if TYPE_CHECKING:
    from workbench.model.training import TrainingSet


class FramePrior:
    """What the model knows of each frame before EM, from all its observed local points
    (``frame_marginals``). Each attribute is computed on first access (EM reads ``scale`` only
    where some evidence is low, ``time_resolution`` only for ``reg_mode="relative"``).

    Attributes
    ----------
    centre : (P, d) array, mean of frame ``j``'s observed local points
    covariance : (P, d, d) array, their covariance (``1/|W_j|``) plus ``reg * I``
    scale : (P, d, d) array, ``Psi_j``: the broad scale of the low-evidence widening, the
        covariance of frame ``j``'s observed local points plus the covariance of all the data seen
        through frame ``j`` (``A_{n,j}^-1 C A_{n,j}^-T`` averaged over ``W_j``), so that it is broad
        even for a frame observed at a single step
    time_resolution : float, ``Delta^2 / 12`` with ``Delta`` the median step between the distinct
        time stamps: the variance of time known only to one sampling step (``reg_mode="relative"``
        adds it to the time coordinate, so that no component is narrower in time than that)
    """

    def __init__(self, training: TrainingSet, reg: float) -> None:
        self._training, self._reg = training, reg
        self.centre = training.centre

    @cached_property
    def _marginal(self) -> np.ndarray:
        """The second moments of each frame's observed centred local points, ``(P, d, d)``."""
        training = self._training
        weights = training.available.T.astype(float)  # (P, N)
        centred = training.centred
        seen_all = training.all_observed  # weights of 1: the same points (copied, so that the
        return np.stack([  # product stays a general one, not numpy's symmetric A^T A)
            (centred[j].copy() if seen_all else centred[j] * weights[j, :, None]).T @ centred[j]
            for j in range(len(weights))
        ]) / np.maximum(weights.sum(1), 1.0)[:, None, None]

    @cached_property
    def covariance(self) -> np.ndarray:
        return self._marginal + self._reg * np.eye(self.centre.shape[1])

    @cached_property
    def scale(self) -> np.ndarray:
        training = self._training
        n_frames, d = self.centre.shape
        data_centred = training.data - training.data.mean(0)
        data_cov = data_centred.T @ data_centred / training.n_points  # (d, d), global coordinates
        groups = training.groups
        steps = np.bincount(groups.index, minlength=groups.n_groups).astype(float)
        per_group = steps[:, None] * groups.available  # (U, P): observed steps of each group
        inverse = groups.inverse_A()
        seen = np.zeros((n_frames, d, d))
        for part in chunk_slices(groups.n_groups, points_per_chunk(1, n_frames, d)):
            mapped = inverse[part] @ data_cov @ np.swapaxes(inverse[part], -1, -2)  # (U_c, P, d, d)
            seen += np.einsum("up,upde->pde", per_group[part], mapped)
        counts = np.maximum(training.available.T.astype(float).sum(1), 1.0)
        return self._marginal + seen / counts[:, None, None]

    @cached_property
    def time_resolution(self) -> float:
        stamps = self._training.stamps
        step = float(np.median(np.diff(stamps))) if stamps.size > 1 else 0.0
        return step**2 / 12.0


def frame_marginals(training: TrainingSet, reg: float) -> FramePrior:
    """Centre, covariance (``+ reg * I``) and broad scale of each frame's observed local points,
    each computed on first access."""
    return FramePrior(training, reg)


_TINY = float(np.finfo(float).tiny)

MIN_DEMONSTRATIONS = 3.0
"""Demonstrations (effective number) from which a frame's Gaussian of a component is trusted."""


def effective_demonstrations(per_demo: np.ndarray) -> np.ndarray:
    """Effective number of demonstrations behind weights split by demonstration, ``(M, ...)`` ->
    ``(...)``: ``(sum_m c_m)^2 / sum_m c_m^2`` (Kish's effective sample size over demonstrations):
    ``M`` when the ``M`` demonstrations contribute equally, 1 when one contributes everything,
    0 without weight."""
    total = per_demo.sum(0)
    squares = (per_demo * per_demo).sum(0)
    return np.where(squares > 0.0, total * total / np.where(squares > 0.0, squares, 1.0), 0.0)


def demo_widening(per_demo_frame: np.ndarray, per_demo_all: np.ndarray, min_demos: float) -> np.ndarray:
    """The widening factor ``1 / s_ij - 1`` of each frame's Gaussian of each component from its
    demonstrations, with the share ``s_ij = min(1, (m_ij - 1) / (t_i - 1))``: ``m_ij`` the
    effective demonstrations behind frame ``j``'s weight in component ``i``, ``t_i = min(min_demos,
    m_i)`` with ``m_i`` those behind component ``i`` in any frame (``s_ij = 1`` where ``t_i <= 1``).

    What a frame's covariance must hold to generalise is the variation *between* demonstrations,
    and ``m`` demonstrations give ``m - 1`` degrees of freedom for it: a frame seen in a single
    demonstration, however many points, knows nothing of it (share 0, floored at
    ``EVIDENCE_FLOOR``: no say), one seen in ``m`` has ``(m - 1) / (t - 1)`` of the say. A frame
    seen in as many demonstrations as the component is not widened (with every frame in every
    demonstration nothing changes). The widening has the form of the point-based one.

    Parameters
    ----------
    per_demo_frame : (M, P, K) array, weight of frame ``j``'s observed points of demonstration ``m``
    per_demo_all : (M, K) array, weight of all points of demonstration ``m``
    min_demos : float >= 1

    Returns
    -------
    widen : (P, K) array >= 0;  demos : (P, K) array, ``m_ij``;  share : (P, K) array in
    [EVIDENCE_FLOOR, 1], ``s_ij``
    """
    demos = effective_demonstrations(per_demo_frame)  # (P, K)
    target = np.minimum(min_demos, effective_demonstrations(per_demo_all))[None]  # (1, K)
    several = target > 1.0
    ratio = (demos - 1.0) / np.where(several, target - 1.0, 1.0)
    share = np.where(several, np.clip(ratio, EVIDENCE_FLOOR, 1.0), 1.0)
    widen = np.where(share < 1.0, 1.0 / share - 1.0, 0.0)
    return widen, demos, share


class FrameStatistics(NamedTuple):
    """``weighted_frame_statistics``: means ``(P, K, d)``, covariances ``(P, K, d, d)``, the point
    evidence ``n_ij (P, K)``, the effective demonstrations ``m_ij (P, K)`` behind it and their
    share ``s_ij (P, K)`` (``demo_widening``)."""

    means: np.ndarray
    covariances: np.ndarray
    evidence: np.ndarray
    demos: np.ndarray
    demo_share: np.ndarray


def default_min_evidence(d: int) -> float:
    """Free parameters of one ``d``-dimensional Gaussian, ``d + d (d + 1) / 2``: from this much
    weight of observed points a component's frame Gaussian is eq 4 unchanged."""
    return d + d * (d + 1) / 2.0


# Evidence below min_evidence * EVIDENCE_FLOOR counts as that much, so that a component that never
# saw a frame gets a finite covariance whose precision is 1e-10 of the broad scale's: negligible.
EVIDENCE_FLOOR = 1e-10


def _weighted_sums(weights: np.ndarray, training: TrainingSet, mask: np.ndarray | None):
    """The two chunked passes of :func:`weighted_frame_statistics`: per frame and component the
    total weight ``(P, K)``, the weighted mean of the centred local points ``(P, K, d)`` and the
    scatter around it ``(P, K, d, d)``; and the weights per demonstration, per frame
    ``(M, P, K)`` and of every point ``(M, K)``."""
    centred = training.centred  # (P, N, d)
    n_frames, n_points, d = centred.shape
    k = weights.shape[-1]
    if mask is None:
        def frame_weights(j: int, part: slice) -> np.ndarray:
            return weights[part, j]
    else:
        def frame_weights(j: int, part: slice) -> np.ndarray:
            return weights[part] * mask[part, j, None]
    parts = list(chunk_slices(n_points, statistics_points_per_chunk(k, d)))
    tiny = _TINY
    total = np.zeros((n_frames, k))
    centred_mean = np.zeros((n_frames, k, d))
    scatter = np.zeros((n_frames, k, d, d))
    n_demos = training.n_demos
    per_demo = np.zeros((n_demos, n_frames, k))
    per_demo_all = np.zeros((n_demos, k))
    for part in parts:  # every step has an observed frame: the largest frame weight is gamma
        w_all = weights[part] if mask is not None else weights[part].max(axis=1)
        per_demo_all += _by_demo(training.demo[part], n_demos).T @ w_all
    for j in range(n_frames):
        for part in parts:
            w = frame_weights(j, part)  # (n, K)
            total[j] += w.sum(0)
            centred_mean[j] += w.T @ centred[j, part]
            per_demo[:, j] += _by_demo(training.demo[part], n_demos).T @ w
        centred_mean[j] /= np.maximum(total[j], tiny)[:, None]
        for part in parts:
            diff = centred[j, part] - centred_mean[j, :, None, :]  # (K, n, d)
            weighted = diff * frame_weights(j, part).T[:, :, None]
            scatter[j] += np.swapaxes(weighted, 1, 2) @ diff
    return total, centred_mean, scatter, per_demo, per_demo_all


def _observed_sums(weights: np.ndarray, training: TrainingSet, by_demo: bool = True):
    """:func:`_weighted_sums` where every frame is observed at every step (``weights (N, K)``):
    the same chunked sums, all frames at once, without the per-frame copies of the weights and
    the per-frame weights by demonstration (they are those of all points). Returns the total
    weight ``(K,)``, the means ``(P, K, d)``, the scatter ``(P, K, d, d)`` and the weight of each
    demonstration ``(M, K)`` (None unless ``by_demo``)."""
    centred = training.centred  # (P, N, d)
    n_frames, n_points, d = centred.shape
    k = weights.shape[-1]
    parts = list(chunk_slices(n_points, statistics_points_per_chunk(k, d)))
    n_demos = training.n_demos
    total = np.zeros(k)
    centred_mean = np.zeros((n_frames, k, d))
    per_demo_all = np.zeros((n_demos, k))
    for part in parts:
        w = weights[part]
        total += w.sum(0)
        centred_mean += np.matmul(w.T, centred[:, part])
        if by_demo:
            per_demo_all += _by_demo(training.demo[part], n_demos).T @ w
    centred_mean /= np.maximum(total, _TINY)[:, None]
    scatter = np.zeros((n_frames, k, d, d))
    for part in parts:
        diff = np.empty((n_frames, k, part.stop - part.start, d))  # centred - mean, (P, K, n, d)
        diff[...] = centred[:, None, part]
        weighted = np.empty_like(diff)  # diff * gamma
        w = weights[part].T  # (K, n)
        for a in range(d):  # coordinate by coordinate: long inner loops, the same numbers
            diff[..., a] -= centred_mean[:, :, None, a]
            np.multiply(diff[..., a], w, out=weighted[..., a])
        scatter += np.swapaxes(weighted, -1, -2) @ diff
    return total, centred_mean, scatter, per_demo_all if by_demo else None


def _sums(weights: np.ndarray, training: TrainingSet, mask: np.ndarray | None, min_demos: float,
          demos_needed: bool = True):
    """The total weight ``(P, K)``, means ``(P, K, d)`` and scatter ``(P, K, d, d)`` of each frame's
    points, and ``demo_widening``'s widening, demonstrations and share ``(P, K)`` each (where every
    frame is observed the demonstrations only change nothing: None unless ``demos_needed``)."""
    if mask is not None and (training.all_observed if mask is training.available else mask.all()):
        # every frame seen at every step: the frames share gamma and the demonstrations' evidence,
        # and no demonstration lacks a frame (share 1, no widening by demonstrations)
        shared, centred_mean, scatter, per_demo_all = _observed_sums(weights, training, demos_needed)
        total = np.empty((centred_mean.shape[0], len(shared)))
        total[:] = shared
        if not demos_needed:
            return total, centred_mean, scatter, (0.0, None, None)
        demos = np.empty_like(total)
        demos[:] = effective_demonstrations(per_demo_all)
        return total, centred_mean, scatter, (0.0, demos, np.ones(total.shape))
    total, centred_mean, scatter, per_demo, per_demo_all = _weighted_sums(weights, training, mask)
    return total, centred_mean, scatter, demo_widening(per_demo, per_demo_all, min_demos)


def weighted_frame_statistics(
    weights: np.ndarray,
    training: TrainingSet,
    scale: np.ndarray,
    reg: np.ndarray | float,
    min_evidence: float,
    ddof: float = 0.0,
    mask: np.ndarray | None = None,
    min_demos: float = MIN_DEMONSTRATIONS,
    demos_needed: bool = True,
) -> FrameStatistics:
    """Per frame and component weighted mean and covariance of the local points (eq 4), widened
    where the evidence is low ("no evidence, no say").

    The evidence ``n_ij`` is the weight of the observed points (the sum over ``W_j``). Where
    ``n_ij >= min_evidence`` the result is exactly eq 4. Below, the covariance is widened by
    ``(min_evidence / n_ij - 1) * Psi_j``: continuous at ``min_evidence`` and with a precision that
    falls to 0 in proportion to ``n_ij`` (``Sigma^-1 ~ (n_ij / min_evidence) Psi_j^-1``), so a frame
    that a component saw at no or few points has (almost) no say in the products, the importance
    and the reproduction. The scatter is summed around each component's own mean (no cancellation).

    Two passes over chunks of points (``workbench.model.chunks``), per frame: the weighted sums
    (one GEMM per chunk), then the scatter around the means (one stacked matmul over the
    components per chunk). Cost is linear in N and the temporaries do not grow with it.

    Parameters
    ----------
    weights : (N, P, K) array, ``gamma_{n,i}`` for ``n in W_j``, else 0; or, with ``mask``, the
        ``(N, K)`` responsibilities ``gamma_{n,i}`` shared by every frame
    training : TrainingSet (its centred local points)
    scale : (P, d, d) array, ``Psi_j``; or the FramePrior, whose ``scale`` is then read only where
        some evidence is low
    reg : float or (P, d) array, added to the diagonal of every covariance
    min_evidence : float >= d + 1, the evidence from which eq 4 is used unchanged
    ddof : 0 for the M-step, 1 for the initialisation (sample covariance, as pbdlib)
    mask : (N, P) bool array, optional, ``n in W_j``: frame ``j``'s weights are
        ``weights * mask[:, j]`` (no ``(N, P, K)`` array is formed)
    min_demos : float, the effective number of demonstrations from which a frame's Gaussian is
        trusted (``demo_widening``; needs ``training.demo``, the demonstration of each point)
    demos_needed : False: where every frame is observed (the demonstrations widen nothing), the
        statistics' ``demos`` and ``demo_share`` are None (EM's iterations before its last)

    Returns
    -------
    FrameStatistics (means, covariances, evidence ``n_ij``, demos ``m_ij``, demo_share)
    """
    total, centred_mean, scatter, (by_demos, demos, demo_share) = _sums(
        weights, training, mask, min_demos, demos_needed
    )
    cov = np.divide(scatter, np.maximum(total - ddof, _TINY)[..., None, None], out=scatter)
    widen = np.maximum(min_evidence / np.maximum(total, min_evidence * EVIDENCE_FLOOR) - 1.0, 0.0)
    widen = np.maximum(widen, by_demos)  # unchanged where every demonstration saw the frame
    if widen.any():  # else adding 0 * Psi_j could only flip the sign of a zero, which + reg undoes
        scale = scale.scale if isinstance(scale, FramePrior) else scale
        cov += widen[..., None, None] * scale[:, None]
    cov += _diagonal(_per_frame(reg, centred_mean.shape[0], centred_mean.shape[2]))[:, None]
    return FrameStatistics(
        centred_mean + training.centre[:, None, :], cov, np.array(total), demos, demo_share
    )


def _per_frame(reg: np.ndarray | float, n_frames: int, d: int) -> np.ndarray:
    """The regularisation of each frame's coordinates, ``(P, d)``."""
    reg = np.asarray(reg, dtype=float)
    return reg if reg.shape == (n_frames, d) else np.broadcast_to(reg, (n_frames, d))


def component_weights(gamma: np.ndarray, training: TrainingSet, stats: FrameStatistics) -> np.ndarray:
    """``gamma.sum(0)``, ``(K,)``: the M-step's weight of each component over all points. Where every
    frame is observed and the points fit in one chunk of ``weighted_frame_statistics``, its
    evidence of any frame is that very sum (the same numbers), and is read from there."""
    n_points, k = gamma.shape
    if training.all_observed and n_points <= statistics_points_per_chunk(k, training.centred.shape[2]):
        return stats.evidence[0]
    return gamma.sum(0)


def _by_demo(demo: np.ndarray, n_demos: int) -> np.ndarray:
    """One-hot ``(n, M)`` of the demonstration of each point."""
    out = np.zeros((len(demo), n_demos))
    out[np.arange(len(demo)), demo] = 1.0
    return out


def _diagonal(values: np.ndarray) -> np.ndarray:
    """Diagonal matrices ``(..., d, d)`` from their diagonals ``(..., d)``."""
    return values[..., :, None] * np.eye(values.shape[-1])
