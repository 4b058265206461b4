"""Gaussian mixture regression over the available frames (eqs 5-7), frame importance (eqs 8-10)
and precision (Fig. 8). The input is time by default, or any subset of the coordinates."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from workbench.model.batched import spd_logdets_of
from workbench.model.conditioning import Conditioner, Split, gmr_logdet, gmr_on_time, mix
from workbench.model.data import TaskParameters
from workbench.model.frame_covariances import (
    frame_importance_given_time,
    importance_of_logdets,
    transformed_covariances,
    weighted_frame_covariances,
)
from workbench.model.gaussian import log_normalize, product_of_gaussians, spd_logdet, spd_solve_identity
from workbench.model.pose_products import (
    frame_covariances_with_pose,
    output_pose_covariance,
    pose_component_moments,
)
from workbench.model.products import FEW_PRODUCTS, FrameGroups, component_moments
from workbench.model.settings import COVARIANCES, FUSIONS, SETTINGS  # noqa: F401 (re-exported)
from workbench.model.time_weights import combined_time_weights


@dataclass(frozen=True)
class Reproduction:
    """A reproduced movement with its flow tube, frame importance and precision.

    Attributes
    ----------
    t : (T,) array, the first input (the time, by default)
    mean : (T, D) array, ``mu_hat_n`` (the output coordinates, in order)
    covariance : (T, D, D) array, ``Sigma_hat_n``
    weights : (T, K) array, ``phi_i(t_n)`` of eq 7
    importance : (T, P) array, ``F_{n,j}`` of eq 8; 0 for an unobserved frame, rows sum to 1
    log_precision : (T,) array, ``log |Sigma_hat_n^-1|``, lowered outside the training range by
        ``D * (log p(x_n) - log p(clip(x_n)))``, ``p`` the model's density of the inputs: 0 inside
        the range, and falling as fast as the data's density beyond it
    available : (T, P) bool array, the frames used at each step
    inputs : (T, I) array, the inputs conditioned on;  input_dims, output_dims : tuples of ints
    extrapolated : (T,) bool array, inputs beyond the training range by more than the margin
    """

    t: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray
    weights: np.ndarray
    importance: np.ndarray
    log_precision: np.ndarray
    available: np.ndarray
    inputs: np.ndarray
    input_dims: tuple[int, ...]
    output_dims: tuple[int, ...]
    extrapolated: np.ndarray

    @property
    def precision(self) -> np.ndarray:
        """``exp(log_precision)`` (``|Sigma_hat_n^-1|`` inside the training range, Fig. 8), ``(T,)``;
        may overflow to inf, use ``log_precision``."""
        with np.errstate(over="ignore"):
            return np.exp(self.log_precision)


@dataclass(frozen=True)
class GMRProblem:
    """What a reproduction needs of the model besides the task and the inputs (see ``reproduce``).

    Attributes
    ----------
    priors : (K,);  means : (P, K, d);  covariances : (P, K, d, d)
    reg : (P, d) array, the regularisation of the local coordinates (``fusion="frames"`` adds its
        output part to each frame's GMR covariance, as pbdlib)
    share : (P, K) array or None, each component's evidence in each frame relative to
        ``min_evidence`` (clipped to ``[1e-10, 1]``); None counts as 1 (plenty)
    local_precision : (P, K, d, d) array or None, ``products.local_precisions(covariances)``
        if the caller keeps it (a fitted model does: it is the same for every reproduction)
    time_trust : (P, K) array or None, the evidence ``n_ij s_ij`` of each frame's time marginal
        of each component (``time_weights``); None counts as equal in every frame
    time_conditionals : (P, K, D, D) array or None, ``frame_covariances.time_conditionals(
        covariances)`` if the caller keeps it (a fitted model does)
    """

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    reg: np.ndarray
    share: np.ndarray | None = None
    local_precision: np.ndarray | None = None
    time_trust: np.ndarray | None = None
    time_conditionals: np.ndarray | None = None


def _evidence_weights(weights: np.ndarray, share: np.ndarray | None) -> np.ndarray:
    """Component weights ``(T, P, K)`` of a frame's own mixture: ``w_i * share_ij``, normalised.

    A component speaks for a frame in proportion to its evidence there, as its precision does: a
    component that never saw the frame, however active, adds ``~ w_i Psi_j`` (its widened
    covariance times its share), never ``w_i * 1e10 Psi_j``. With plenty of evidence this is ``w``.
    """
    if share is None or (share == 1.0).all():
        return weights if weights.ndim == 3 else weights[:, None, :]
    weighted = weights * share if weights.ndim == 3 else weights[:, None, :] * share[None]
    return weighted / weighted.sum(-1, keepdims=True)


def _check_untransformed_inputs(groups: FrameGroups, split: Split) -> None:
    """``fusion="frames"`` runs GMR on the inputs inside each frame, so each observed frame must
    leave them alone: ``A[in] = e_in``, ``A[out, in] = 0`` and ``b[in] = 0`` (true of time in the
    dust task)."""
    inputs, outputs = list(split.inputs), list(split.outputs)
    d = groups.A.shape[-1]
    rows = groups.A[..., inputs, :]
    row_ok = np.all(np.isclose(rows, np.eye(d)[inputs]), axis=(-2, -1))
    column_ok = np.all(np.isclose(groups.A[..., outputs, :][..., inputs], 0.0), axis=(-2, -1))
    offset_ok = np.all(np.isclose(groups.b[..., inputs], 0.0), axis=-1)
    bad = groups.available & ~(row_ok & column_ok & offset_ok)
    if bad.any():
        j = int(np.argwhere(bad)[0][1])
        if split.inputs == (0,):
            what, rule = "time", "A[0] = e_0, A[1:, 0] = 0, b[0] = 0"
        else:
            what, rule = f"the input coordinates {split.inputs}", "A[in] = e_in, A[out, in] = 0, b[in] = 0"
        raise ValueError(
            f'fusion="frames" needs frames that do not transform {what} ({rule}); frame {j} does. '
            'Use fusion="components", which works with any frames'
        )


def _components(model: GMRProblem, inputs, task, split, groups, covariance):
    """Paper fusion: products over the available frames (eqs 1-2), then GMR (eqs 5-7);
    importance from ``phi_i`` and each observed frame's ``A Z^Sigma A^T`` (eqs 8-10)."""
    g = groups.index
    log_prior = np.log(np.maximum(model.priors, np.finfo(float).tiny))
    pose = task.pose_covariance
    if pose is None:  # the paper's frames, exactly known
        mean, cov = component_moments(groups, model.means, model.covariances, model.local_precision)  # eq 2
    else:  # uncertain origins: per step, A Z^Sigma A^T + C (pose_products)
        mean, cov = pose_component_moments(
            task.A, task.b, task.available, pose, model.means, model.covariances
        )
    what = "component covariance (eq 2)"
    if pose is None and split.inputs == (0,) and groups.n_groups * len(log_prior) <= FEW_PRODUCTS:
        phi, log_norm, out_mean, out_cov, input_log_density = gmr_on_time(
            mean, cov, g, inputs, log_prior, covariance, what
        )
    else:
        conditioner = Conditioner.of(mean, cov, split, what)
        if pose is None and 1 < groups.n_groups < len(g):  # one group (constant frames) broadcasts
            conditioner = conditioner.take(g)  # over the steps as it is, one per step is in step order
        x = inputs[:, None, :]
        phi, log_norm = log_normalize(log_prior + conditioner.log_marginal(x), axis=-1)
        out_mean, out_cov = mix(phi, conditioner.mean(x), conditioner.cond_cov, covariance)

        def input_log_density(points: np.ndarray) -> np.ndarray:
            return log_normalize(log_prior + conditioner.log_marginal(points[:, None, :]), axis=-1)[1]

    weights = _evidence_weights(phi, model.share)  # (T, P, K)
    frame_importance = partial(_component_importance, model, task, split, groups, weights)
    return out_mean, out_cov, phi, frame_importance, log_norm, input_log_density


def _component_importance(model: GMRProblem, task, split, groups, weights, out_cov):
    """Eq 8's importance ``(T, P)`` and ``log |Sigma_hat_n|`` ``(T,)`` for ``fusion="components"``:
    for time and exactly known frames without forming eq 9 per step
    (``frame_importance_given_time``) where that can answer, otherwise from eq 9 (or 10) itself."""
    pose = task.pose_covariance
    if split.inputs == (0,) and pose is None:
        fast = frame_importance_given_time(
            groups, model.covariances, weights, out_cov, task.available, model.time_conditionals
        )
        if fast is not None:
            return fast
    g = groups.index
    if split.inputs == (0,):  # time: eq 9 by GEMMs from the linear part of the conditional
        per_frame = weighted_frame_covariances(groups, model.covariances, weights)
        if pose is not None:  # C is zero on time: the conditional of S + C is that of S, plus C_oo
            per_frame = per_frame + output_pose_covariance(pose, split.inputs, split.outputs)
    else:
        if pose is None:
            frame_cov = transformed_covariances(groups, model.covariances)  # (U, P, K, d, d)
        else:
            frame_cov, g = frame_covariances_with_pose(groups, model.covariances, pose), np.arange(len(g))
        frame_cond = Conditioner.of(
            np.zeros(frame_cov.shape[:-1]), frame_cov, split, "frame covariance (eq 10)"
        ).cond_cov
        per_frame = np.einsum("npk,npkde->npde", weights, frame_cond[g])
    return _importance_and_logdet(per_frame, "frame covariance (eq 9)", task.available, out_cov)


def _importance_and_logdet(frame_cov, what: str, available: np.ndarray, out_cov: np.ndarray):
    """Eq 8's importance from the per-frame covariances ``(T, P, D, D)``, and ``log |Sigma_hat_n|``."""
    logdet_frames, logdet_out = _logdets(frame_cov, what, out_cov)
    return importance_of_logdets(logdet_frames, available), logdet_out


def _frames(model: GMRProblem, inputs, task, split, groups, covariance):
    """pbdlib ``demo_TPGMR01.m``: GMR in each frame, mapped by the output block of ``A`` and
    ``b``, fused by the product over the available frames."""
    g = groups.index
    outputs = list(split.outputs)
    log_prior = np.log(np.maximum(model.priors, np.finfo(float).tiny))
    conditioner = Conditioner.of(model.means, model.covariances, split, "local covariance Z^Sigma")
    x = inputs[:, None, None, :]
    h, _ = log_normalize(log_prior + conditioner.log_marginal(x), axis=-1)  # (T, P, K)
    used = task.available.astype(float)
    weights, pooled = combined_time_weights(h, task.available, model.time_trust)
    if pooled:  # one time marginal for every frame: time is not transformed (time_weights)
        h = np.broadcast_to(weights[:, None, :], h.shape)
    local_mean, local_cov = mix(
        _evidence_weights(h, model.share), conditioner.mean(x), conditioner.cond_cov[None], covariance
    )
    local_cov = local_cov + model.reg[:, outputs][..., :, None] * np.eye(len(outputs))
    A_out = groups.A[g][..., outputs, :][..., outputs]
    frame_mean = np.einsum("npde,npe->npd", A_out, local_mean) + groups.b[g][..., outputs]
    frame_cov = A_out @ local_cov @ np.swapaxes(A_out, -1, -2)
    if task.pose_covariance is not None:  # an uncertain origin adds its output block
        frame_cov = frame_cov + output_pose_covariance(task.pose_covariance, split.inputs, split.outputs)
    frame_precision = spd_solve_identity(frame_cov, "frame covariance")
    precision_mean = np.einsum("npde,npe->npd", frame_precision, frame_mean)
    out_mean, precision, _ = product_of_gaussians(frame_precision, precision_mean, task.available)
    out_cov = spd_solve_identity(precision)

    def input_log_density(points: np.ndarray) -> np.ndarray:
        per_frame = log_normalize(log_prior + conditioner.log_marginal(points[:, None, None, :]), axis=-1)[1]
        return (used * per_frame).sum(1) / used.sum(1)

    log_norm = input_log_density(inputs)
    importance = partial(_importance_and_logdet, frame_cov, "covariance", task.available)
    return out_mean, out_cov, weights, importance, log_norm, input_log_density


def _logdets(frame_cov: np.ndarray, what: str, out_cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``log |Sigma_{n,j}|`` of the per-frame covariances ``(T, P, D, D)`` (eq 8) and
    ``log |Sigma_hat_n|`` of the GMR covariances ``(T, D, D)`` (NaN where ``out_cov`` is not
    finite), in one factorisation when both are fine; otherwise each on its own, for its own error."""
    both = spd_logdets_of(frame_cov, out_cov)
    if both is not None:
        return both[0], both[1]
    frames = spd_logdet(frame_cov, what)
    if not np.all(np.isfinite(out_cov)):
        return frames, np.full(len(out_cov), np.nan)
    return frames, gmr_logdet(out_cov)


def _outside_range(input_range, inputs, log_norm, input_log_density, margin: float):
    """Per step: the drop ``min(0, log p(x) - log p(clip(x)))`` of the inputs' log density beyond
    the training range (0 inside it), and whether the input is beyond it by more than ``margin``
    of the range. ``(T,)`` float and ``(T,)`` bool arrays."""
    drop = np.zeros(len(inputs))
    if input_range is None:
        return drop, np.zeros(len(inputs), dtype=bool)
    low, high = input_range
    clipped = np.clip(inputs, low, high)
    beyond = (clipped != inputs).any(axis=1)
    if beyond.any():
        drop = np.where(beyond, np.minimum(log_norm - input_log_density(clipped), 0.0), 0.0)
    slack = margin * (high - low)
    return drop, ((inputs < low - slack) | (inputs > high + slack)).any(axis=1)


def _fused(model: GMRProblem, inputs: np.ndarray, task: TaskParameters, split: Split, fusion: str,
           covariance: str):
    """GMR of ``model`` at ``inputs`` with the frames fused per component or per frame
    (``fusion``; both settings checked by their spec)."""
    SETTINGS["fusion"].check(fusion)
    SETTINGS["covariance"].check(covariance)
    groups = FrameGroups.from_frames(task.A, task.b, task.available)
    if fusion == "frames":
        _check_untransformed_inputs(groups, split)
    run = _components if fusion == "components" else _frames
    return run(model, inputs, task, split, groups, covariance)


def _finite_reproduction(
    inputs: np.ndarray, split: Split, task: TaskParameters, mean: np.ndarray, covariance: np.ndarray,
    weights: np.ndarray, *, importance: np.ndarray, log_precision: np.ndarray, extrapolated: np.ndarray,
) -> Reproduction:
    """The :class:`Reproduction`, or ``ValueError`` if its mean, precision or importance is not
    finite (frames far outside the range of the training data)."""
    finite = (np.isfinite(x).all() for x in (mean, log_precision, importance))
    if not all(finite):
        raise ValueError(
            "the reproduction is not finite: the task's frames are too far outside the range of the "
            "training data (e.g. a pose of 1e100 m); move the frames closer to where they were demonstrated"
        )
    return Reproduction(
        t=inputs[:, 0].copy(),
        mean=mean,
        covariance=covariance,
        weights=weights,
        importance=importance,
        log_precision=log_precision,
        available=task.available.copy(),
        inputs=inputs.copy(),
        input_dims=split.inputs,
        output_dims=split.outputs,
        extrapolated=extrapolated,
    )


def reproduce(
    priors: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    t: np.ndarray,
    task: TaskParameters,
    fusion: str = "components",
    covariance: str = "paper",
    reg: np.ndarray | float = 0.0,
    *,
    input_dims=(0,),
    share: np.ndarray | None = None,
    input_range: np.ndarray | None = None,
    margin: float = 0.05,
    local_precision: np.ndarray | None = None, time_trust: np.ndarray | None = None,
    time_conditionals: np.ndarray | None = None,
) -> Reproduction:
    """GMR for a task, conditioned on ``t`` (times ``(T,)``, or ``(T, I)`` values of the
    coordinates ``input_dims``).

    ``fusion="components"`` (paper): per step and component the product over the available
    frames (eqs 1-2), then GMR (eqs 5-7); importance from ``phi_i`` and each observed frame's
    ``A Z^Sigma A^T`` (eqs 8-10), each component weighted by its evidence in the frame.

    ``fusion="frames"`` (pbdlib ``demo_TPGMR01.m``): GMR in each frame with its own weights
    ``h_{i,j}``, covariance ``sum h^2 S`` ("paper") or moment-matched
    ``sum h (S + (m_i - m)(m_i - m)^T)`` ("moment", pbdlib's choice), ``+ reg``; mapped by the output
    block of ``A`` and ``b``, then fused by the product over the available frames. ``weights`` is
    the mean of ``h`` over the available frames; importance is eq 8 on the mapped per-frame
    covariances.

    Parameters
    ----------
    priors : (K,);  means : (P, K, d);  covariances : (P, K, d, d)
    t : (T,) or (T, I);  task : TaskParameters with T steps
    reg : float or (P, d) array, the regularisation of the local coordinates (``fusion="frames"``
        adds its output part to each frame's GMR covariance)
    share : (P, K) array or None, each component's evidence relative to ``min_evidence``
        (``[1e-10, 1]``); None counts as plenty
    input_range : (2, I) array or None, min and max of the training inputs; beyond it
        ``log_precision`` falls, and beyond it by more than ``margin`` of it a step is
        ``extrapolated``
    local_precision, time_conditionals : ``products.local_precisions(covariances)`` and
        ``frame_covariances.time_conditionals(covariances)`` or None (computed here)
    """
    d = means.shape[-1]
    split = Split.of(input_dims, d)
    inputs = np.asarray(t, dtype=float).reshape(len(t), -1)
    reg = np.broadcast_to(np.asarray(reg, dtype=float), (means.shape[0], d))
    model = GMRProblem(priors, means, covariances, reg, share, local_precision, time_trust, time_conditionals)
    out_mean, out_cov, weights, frame_importance, log_norm, input_log_density = _fused(
        model, inputs, task, split, fusion, covariance
    )
    importance, logdet_out = frame_importance(out_cov)
    drop, extrapolated = _outside_range(input_range, inputs, log_norm, input_log_density, margin)
    return _finite_reproduction(
        inputs, split, task, out_mean, out_cov, weights,
        importance=importance,
        log_precision=-logdet_out + len(split.outputs) * drop, extrapolated=extrapolated,
    )
