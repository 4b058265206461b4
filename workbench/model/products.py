"""Per-step products of the linearly transformed component Gaussians (eqs 1-2, 10).

Task frames are often constant over long stretches (constant per demonstration in the dust task),
so the products are computed once per run of equal consecutive ``(A_n, b_n, V_n)`` and gathered
back to the time steps. Tracked frames change at every step; then every step is its own run, and
the products are formed for a chunk of steps at a time, in precision form, frame by frame:

    Lambda_{n,i} = sum_{j in V_n} A_nj^-T Lambda_ij A_nj^-1,
    eta_{n,i}    = sum_{j in V_n} A_nj^-T Lambda_ij (Z^mu_ij + A_nj^-1 b_nj),

as two matrix products per chunk (one GEMM per frame, one stacked matmul per step), followed by a
batched Cholesky factorisation of ``Lambda`` (``workbench.model.batched``) that gives the mean,
the log-determinant and the quadratic form of the product Gaussian. Memory stays bounded by the
chunk size (``workbench.model.chunks``), whatever the number of steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from workbench.model.batched import (
    cholesky_entries,
    inverse_from_factor,
    logdet_entries,
    quadratic_lower,
    solve_lower,
    solve_upper_transposed,
)
from workbench.model.chunks import chunk_slices, points_per_chunk
from workbench.model.data import broadcast_over_steps, constant_runs
from workbench.model.gaussian import LOG_2PI, identity, inverse_cholesky

# OpenBLAS multithreads a GEMM with m * n * k above about 4 * 65536.
GEMM_SINGLE_THREAD = 200_000


@dataclass(frozen=True)
class FrameGroups:
    """Runs of equal consecutive frame configurations of a stack of steps.

    Attributes
    ----------
    A : (U, P, d, d) array; unobserved frames are replaced by the identity (None in groups made by
        ``inverses_of_frames``, which keep only ``extended_inverse``)
    b : (U, P, d) array; unobserved frames are replaced by 0 (None likewise)
    available : (U, P) bool array
    index : (N,) int array, the group of each step (non-decreasing, runs are consecutive)
    """

    A: np.ndarray | None
    b: np.ndarray | None
    available: np.ndarray
    index: np.ndarray

    @classmethod
    def from_frames(cls, A: np.ndarray, b: np.ndarray, available: np.ndarray) -> FrameGroups:
        """Group steps ``A (N, P, d, d)``, ``b (N, P, d)``, ``available (N, P)`` by configuration."""
        n, p, d, _ = A.shape
        if broadcast_over_steps(A) and broadcast_over_steps(b):  # one set of frames: group by
            if available.all():  # every frame seen throughout (a drag): one group
                index = np.zeros(n, dtype=np.intp)
                return cls(A[0][None].copy(), b[0][None].copy(), available[:1].copy(), index)
            first, index = constant_runs(available)  # availability alone
            seen = available[first]
            return cls(np.where(seen[..., None, None], A[0], np.eye(d)),
                       np.where(seen[..., None], b[0], 0.0), seen, index)
        A = np.where(available[..., None, None], A, np.eye(d))
        b = np.where(available[..., None], b, 0.0)
        first, index = _runs(A, b, available)
        if first.size == n:  # every step is its own group: no gathered copies
            return cls(A, b, np.ascontiguousarray(available), index)
        return cls(A[first], b[first], available[first], index)

    @classmethod
    def inverses_of_frames(cls, A: np.ndarray, b: np.ndarray, available: np.ndarray) -> FrameGroups:
        """The groups of ``from_frames`` holding only ``extended_inverse`` (what EM reads), built
        in chunks of steps: no masked copy of ``A (N, P, d, d)`` is formed or kept."""
        n, p, d, _ = A.shape
        first, index = _masked_runs(A, b, available)
        extended = np.empty((p, first.size, d + 1, d))
        for part in chunk_slices(first.size, points_per_chunk(1, p, d)):
            steps = first[part]
            seen = available[steps]
            masked_A = np.where(seen[..., None, None], A[steps], np.eye(d))
            masked_b = np.where(seen[..., None], b[steps], 0.0)
            extended[:, part] = _extended_inverse(masked_A, masked_b)[0]
        groups = cls(None, None, np.ascontiguousarray(available[first]), index)
        groups.__dict__["extended_inverse"] = extended  # the cached_property's value
        return groups

    @property
    def n_groups(self) -> int:
        return self.available.shape[0]

    def local(self, data: np.ndarray) -> np.ndarray:
        """``A^-1 (xi - b)`` for each step and frame: ``data (N, d)`` -> ``(N, P, d)``."""
        n_steps = len(self.index)
        n_frames, dim = self.available.shape[1], data.shape[1]
        out = np.empty((n_steps, n_frames, dim))
        for part in chunk_slices(n_steps, points_per_chunk(1, n_frames, dim)):
            group = self.index[part]
            extended = self.extended_inverse[:, group]  # (P, n, d + 1, d)
            # A^-1 xi - A^-1 b, with A^-T and (A^-1 b)^T the rows of the extended inverse
            moved = (data[part][None, :, None, :] @ extended[:, :, :dim])[:, :, 0] - extended[:, :, dim]
            out[part] = moved.transpose(1, 0, 2)
        return out

    def inverse_A(self) -> np.ndarray:
        """``A^-1`` of each group and frame, ``(U, P, d, d)`` (a view of the cached inverses)."""
        return np.swapaxes(self.extended_inverse[:, :, :-1, :], -1, -2).transpose(1, 0, 2, 3)

    @cached_property
    def extended_inverse(self) -> np.ndarray:
        """``[A^-T; (A^-1 b)^T]`` of each frame and group, ``(P, U, d + 1, d)``, computed once
        (and with it ``rigid``).

        Frame-major so that a chunk of groups of one frame is one contiguous ``(U_c (d + 1), d)``
        matrix for a GEMM.
        """
        n_groups, n_frames, d, _ = self.A.shape
        extended = np.empty((n_frames, n_groups, d + 1, d))
        rigid = np.empty((n_groups, n_frames), dtype=bool)
        for part in chunk_slices(n_groups, points_per_chunk(1, n_frames, d)):
            extended[:, part], rigid[part] = _extended_inverse(self.A[part], self.b[part])
        self.__dict__.setdefault("rigid", rigid)  # the cached_property's value
        return extended

    @cached_property
    def rigid(self) -> np.ndarray:
        """``(U, P)`` bool, the frames with ``A^T A = I`` to ``ORTHONORMAL_TOLERANCE`` (the identity
        of an unobserved frame, rotations, reflections), inverted by their transpose."""
        return _rigid(self.A)

    @cached_property
    def log_abs_det(self) -> np.ndarray:
        """``log |det A|`` of each group's frames ``(U, P)``: 0 for a rigid frame, whose ``|det A|``
        is 1 to ``ORTHONORMAL_TOLERANCE``."""
        out = np.zeros(self.rigid.shape)
        if not self.rigid.all():
            out[~self.rigid] = np.linalg.slogdet(self.A[~self.rigid])[1]
        return out

    def group_span(self, start: int, stop: int) -> tuple[int, int]:
        """The groups ``[first, last)`` of the steps ``start..stop - 1``."""
        return int(self.index[start]), int(self.index[stop - 1]) + 1


def _extended_inverse(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[A^-T; (A^-1 b)^T]`` of masked frames ``A (U, P, d, d)``, ``b (U, P, d)``: ``(P, U, d + 1, d)``,
    and which frames are rigid ``(U, P)`` (``_inverse_and_rigid``)."""
    d = A.shape[-1]
    inverse, rigid = _inverse_and_rigid(A)
    extended = np.empty((A.shape[1], A.shape[0], d + 1, d))
    extended[:, :, :d] = inverse.transpose(1, 0, 3, 2)
    extended[:, :, d] = (inverse @ b[..., None])[..., 0].transpose(1, 0, 2)
    return extended, rigid


# A frame whose ``A^T A`` is the identity to this tolerance (entrywise) is inverted by its
# transpose: ``A^-1 = (A^T A)^-1 A^T = A^T + O(tolerance)``.
ORTHONORMAL_TOLERANCE = 1e-13


def _rigid(A: np.ndarray) -> np.ndarray:
    """Whether ``A^T A = I`` to ``ORTHONORMAL_TOLERANCE`` (entrywise) for frames ``(..., d, d)``."""
    error = np.abs(np.swapaxes(A, -1, -2) @ A - identity(A.shape[-1]))
    return (error <= ORTHONORMAL_TOLERANCE).all(axis=(-2, -1))


# Up to this many frames, ``_inverse_and_rigid`` transposes and checks them all (a reproduction's
# few groups); beyond, it leaves the identities out first (a training set's many hidden frames).
FEW_FRAMES = 64


def _inverse_and_rigid(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A^-1`` of frames ``(..., d, d)`` and which are rigid ``(...)``: identity frames (a fixed
    base frame, and every hidden frame, which is replaced by the identity) are not inverted, rigid
    ones (rotations and reflections: a tracker's poses) are transposed, the others inverted by
    LAPACK."""
    eye = identity(A.shape[-1])
    if A[..., 0, 0].size <= FEW_FRAMES:  # the identity's transpose is itself: no need to find it
        inverse = np.swapaxes(A, -1, -2).copy()
        rigid = (np.abs(inverse @ A - eye) <= ORTHONORMAL_TOLERANCE).all(axis=(-2, -1))
        if not rigid.all():
            inverse[~rigid] = np.linalg.inv(A[~rigid])
        return inverse, rigid
    moving = ~(A == eye).all(axis=(-2, -1))
    inverse = np.broadcast_to(eye, A.shape).copy()
    frames = A[moving]
    inverted = np.swapaxes(frames, -1, -2).copy()
    rigid = (np.abs(inverted @ frames - eye) <= ORTHONORMAL_TOLERANCE).all(axis=(-2, -1))
    if not rigid.all():
        inverted[~rigid] = np.linalg.inv(frames[~rigid])
    inverse[moving] = inverted
    all_rigid = ~moving
    all_rigid[moving] = rigid
    return inverse, all_rigid


def _inverse_frames(A: np.ndarray) -> np.ndarray:
    """``A^-1`` of frames ``(..., d, d)`` (``_inverse_and_rigid``)."""
    return _inverse_and_rigid(A)[0]


def _masked_runs(
    A: np.ndarray, b: np.ndarray, available: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``_runs`` of the masked frames (unobserved ones read as the identity and 0), computed from
    the unmasked ``A``, ``b`` in chunks of steps: two steps are equal when they see the same
    frames and those frames are equal."""
    n, p, d, _ = A.shape
    change = np.ones(n, dtype=bool)
    for part in chunk_slices(n - 1, points_per_chunk(1, p, d)):
        now, before = slice(part.start + 1, part.stop + 1), part
        differs = (A[now] != A[before]).any(axis=(2, 3)) | (b[now] != b[before]).any(axis=2)
        seen = available[now]
        change[now] = (seen != available[before]).any(axis=1) | (differs & seen).any(axis=1)
    return np.flatnonzero(change), np.cumsum(change) - 1


def _runs(A: np.ndarray, b: np.ndarray, available: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of equal consecutive ``(A_n, b_n, V_n)``: first step of each run, run of each step."""
    n = A.shape[0]
    change = np.ones(n, dtype=bool)
    change[1:] = (
        (A[1:] != A[:-1]).any(axis=(1, 2, 3))
        | (b[1:] != b[:-1]).any(axis=(1, 2))
        | (available[1:] != available[:-1]).any(axis=1)
    )
    return np.flatnonzero(change), np.cumsum(change) - 1


@dataclass(frozen=True)
class LocalPrecisions:
    """The component Gaussians of each frame in precision form, computed once per E-step.

    Attributes
    ----------
    stacked : (P, d, K d) array, ``Lambda_ij[b, a]`` at ``[j, b, i d + a]``
    precision_mean : (P, K, d) array, ``Lambda_ij Z^mu_ij``
    """

    stacked: np.ndarray
    precision_mean: np.ndarray

    @classmethod
    def from_model(cls, means: np.ndarray, covariances: np.ndarray) -> LocalPrecisions:
        """From ``Z^mu (P, K, d)`` and ``Z^Sigma (P, K, d, d)`` (through their Cholesky factors)."""
        precision = local_precisions(covariances)
        p, k, d, _ = precision.shape
        stacked = np.ascontiguousarray(precision.transpose(0, 2, 1, 3)).reshape(p, d, k * d)
        return cls(stacked, (precision @ means[..., None])[..., 0])

    @property
    def n_components(self) -> int:
        return self.precision_mean.shape[1]


def gemm_rows(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``left @ right`` in blocks of rows small enough that OpenBLAS runs each on one thread: its
    threads cost more than they save on these thin products, and far more on a busy machine."""
    rows = max(1, GEMM_SINGLE_THREAD // (left.shape[1] * right.shape[1]))
    if left.shape[0] <= rows:
        return left @ right
    out = np.empty((left.shape[0], right.shape[1]))
    for start in range(0, left.shape[0], rows):
        np.matmul(left[start : start + rows], right, out=out[start : start + rows])
    return out


def _frame_term(
    extended: np.ndarray, local: LocalPrecisions, j: int, inverse: np.ndarray | None = None
) -> np.ndarray:
    """Frame ``j``'s term of the summed precision and information of groups with extended inverses
    ``extended (U_c, d + 1, d)``: ``(U_c, (d + 1) K, d)``, row ``(r, i)``; ``inverse`` is the
    (masked) ``A^-1 (U_c, d, d)``, by default unmasked from ``extended``."""
    n_groups, rows, d = extended.shape
    k = local.n_components
    # [u, (r, i), a] = ([A^-T; c^T] Lambda_ij)[r, a], r = d adding Lambda_ij Z^mu_ij: one GEMM
    left = gemm_rows(extended.reshape(n_groups * rows, d), local.stacked[j])
    left = left.reshape(n_groups, rows, k, d)
    left[:, d] += local.precision_mean[j]
    if inverse is None:
        inverse = np.swapaxes(extended[:, :d], -1, -2)
    return left.reshape(n_groups, rows * k, d) @ inverse


def summed_precisions(
    groups: FrameGroups, local: LocalPrecisions, first: int, last: int
) -> tuple[np.ndarray, np.ndarray]:
    """``Lambda_{u,i}`` and ``eta_{u,i}`` of the groups ``first..last - 1`` (eqs 1-2, information form).

    Returns
    -------
    precision : (d, d, U_c, K) entry-major view, ``sum_{j in V_u} A^-T Lambda_ij A^-1``
    information : (d, U_c, K) view, ``sum_{j in V_u} A^-T Lambda_ij (Z^mu_ij + A^-1 b)``
    """
    extended = groups.extended_inverse[:, first:last]  # (P, U_c, d + 1, d)
    p, n_groups, rows, d = extended.shape
    k = local.n_components
    seen = groups.available[first:last]
    summed = None
    masked = np.empty((n_groups, d, d))  # contiguous, so that the stacked matmul runs on BLAS
    for j in range(p):
        if np.all(extended[j] == extended[j, :1]):  # a frame that does not move in this span
            term = seen[:, j, None, None] * _frame_term(extended[j, :1], local, j)
        else:
            np.multiply(np.swapaxes(extended[j, :, :d], -1, -2), seen[:, j, None, None], out=masked)
            term = _frame_term(extended[j], local, j, masked)
        if summed is None:
            summed = term
        else:
            summed += term
    summed = summed.reshape(n_groups, rows, k, d)
    return summed[:, :d].transpose(1, 3, 0, 2), summed[:, d].transpose(2, 0, 1)


def product_factors(precision: np.ndarray, information: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cholesky factor and mean of products in information form (``summed_precisions``' output).

    Returns
    -------
    factor : (d, d, *batch) entry-major lower factor ``L`` with ``Sigma_{u,i}^-1 = L L^T``
    mean : (d, *batch) array, ``mu_{u,i}`` of eq 2
    """
    factor = cholesky_entries(precision, "summed precision")
    return factor, solve_upper_transposed(factor, solve_lower(factor, information))


def log_product_densities(
    groups: FrameGroups, local: LocalPrecisions, data: np.ndarray, start: int, stop: int
) -> np.ndarray:
    """``log N(xi_n | mu_{n,i}, Sigma_{n,i})`` of the steps ``start..stop - 1``: ``(stop - start, K)``.

    ``data`` is ``(N, d)``, all steps; the products are formed once per group in the span.
    """
    first, last = groups.group_span(start, stop)
    factor, mean = product_factors(*summed_precisions(groups, local, first, last))
    logdet_precision = logdet_entries(factor)  # (U_c, K)
    if last - first != stop - start:  # runs of equal frames: gather the groups' products
        within = groups.index[start:stop] - first
        factor, mean, logdet_precision = factor[:, :, within], mean[:, within], logdet_precision[within]
    d = data.shape[1]
    diff = data[start:stop].T[:, :, None] - mean
    return -0.5 * (quadratic_lower(factor, diff) - logdet_precision + d * LOG_2PI)


def component_products(
    groups: FrameGroups, means: np.ndarray, covariances: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``N(mu_{n,i}, Sigma_{n,i})``: product over the available frames of each group (eqs 1-2).

    Returns
    -------
    mean : (U, K, d) array
    precision : (U, K, d, d) array, ``Sigma_{n,i}^-1``
    logdet_precision : (U, K) array
    """
    local = LocalPrecisions.from_model(means, covariances)
    p, k, d = local.precision_mean.shape
    n_groups = groups.n_groups
    mean = np.empty((n_groups, k, d))
    precision = np.empty((n_groups, k, d, d))
    logdet = np.empty((n_groups, k))
    for part in chunk_slices(n_groups, points_per_chunk(k, p, d)):
        summed, information = summed_precisions(groups, local, part.start, part.stop)
        factor, part_mean = product_factors(summed, information)
        mean[part] = part_mean.transpose(1, 2, 0)
        precision[part] = summed.transpose(2, 3, 0, 1)
        logdet[part] = logdet_entries(factor)
    return mean, precision, logdet


# Up to this many products (groups x components), numpy's batched Cholesky on (U K, d, d)
# stacks beats the entry-major routines, whose few dozen small array operations per chunk pay
# off only on long stacks (a reproduction with constant frames has one group: K products).
FEW_PRODUCTS = 256


def local_precisions(covariances: np.ndarray) -> np.ndarray:
    """``Lambda_ij = (Z^Sigma_ij)^-1`` of the components in each frame, ``(P, K, d, d)``, through
    their Cholesky factors (a model's are the same for every reproduction: callers may keep them)."""
    inv_chol, _ = inverse_cholesky(covariances, "local covariance Z^Sigma")
    return np.swapaxes(inv_chol, -1, -2) @ inv_chol


def component_moments(
    groups: FrameGroups, means: np.ndarray, covariances: np.ndarray,
    local_precision: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(U, K, d)`` and covariance ``(U, K, d, d)`` of the product of each group (eq 2),
    the covariance from the Cholesky factor of the summed precision (no second factorisation).
    ``local_precision`` is ``local_precisions(covariances)`` if the caller has it."""
    if groups.n_groups * means.shape[1] <= FEW_PRODUCTS:
        if local_precision is None:
            local_precision = local_precisions(covariances)
        return _few_component_moments(groups, means, local_precision)
    local = LocalPrecisions.from_model(means, covariances)
    p, k, d = local.precision_mean.shape
    n_groups = groups.n_groups
    mean = np.empty((n_groups, k, d))
    covariance = np.empty((n_groups, k, d, d))
    for part in chunk_slices(n_groups, points_per_chunk(k, p, d)):
        factor, part_mean = product_factors(*summed_precisions(groups, local, part.start, part.stop))
        mean[part] = part_mean.transpose(1, 2, 0)
        covariance[part] = inverse_from_factor(factor).transpose(2, 3, 0, 1)
    return mean, covariance


def _few_component_moments(
    groups: FrameGroups, means: np.ndarray, local_precision: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``component_moments`` for few products, with stacked matmuls over ``(U, P, K)``:

    ``Lambda_{u,i} = sum_j s_uj A^-T Lambda_ij A^-1``, ``eta_{u,i} = sum_j s_uj A^-T Lambda_ij
    (Z^mu_ij + A^-1 b)`` (``s_uj`` 1 where frame ``j`` is observed), then ``Sigma = Lambda^-1``
    and ``mu = Sigma eta`` through one Cholesky factor of each ``Lambda``.
    """
    d = means.shape[-1]
    kept = "extended_inverse" in groups.__dict__
    if groups.A is not None and not kept and groups.A[..., 0, 0].size <= FEW_FRAMES:
        inverse, rigid = _inverse_and_rigid(groups.A)  # (U, P, d, d): the extended form is not needed
        groups.__dict__.setdefault("rigid", rigid)
        inverse_T = np.swapaxes(inverse, -1, -2)[:, :, None]  # (U, P, 1, d, d) A^-T
        offset = (inverse @ groups.b[..., None])[..., 0]  # (U, P, d), A^-1 b
    else:
        extended = groups.extended_inverse  # (P, U, d + 1, d): [A^-T; (A^-1 b)^T]
        inverse_T = extended[:, :, None, :d].transpose(1, 0, 2, 3, 4)
        offset = extended[:, :, d].transpose(1, 0, 2)
    weighted = inverse_T @ local_precision  # (U, P, K, d, d), A^-T Lambda_ij (0 unseen)
    if not groups.available.all():
        weighted = groups.available[:, :, None, None, None].astype(float) * weighted
    precision = (weighted @ np.swapaxes(inverse_T, -1, -2)).sum(1)  # (U, K, d, d)
    shifted = means[None] + offset[:, :, None]  # Z^mu + A^-1 b
    information = (weighted @ shifted[..., None]).sum(1)  # (U, K, d, 1)
    factor_inverse, _ = inverse_cholesky(precision, "summed precision")
    covariance = np.swapaxes(factor_inverse, -1, -2) @ factor_inverse
    return (covariance @ information)[..., 0], covariance
