"""The flow tube of a reproduction (the paper's "probabilistic flow tube"): a trimesh mesh."""

from __future__ import annotations

import numpy as np
import trimesh

TUBE_RING = 16
"""Vertices per cross-section ring of the flow tube."""


def flow_tube(
    mean: np.ndarray, covariance: np.ndarray, ring: int = TUBE_RING, n_sigma: float = 1.0
) -> trimesh.Trimesh:
    """A closed tube along ``mean`` whose cross-sections are the ``n_sigma`` covariance ellipses.

    Each cross-section lies in the plane normal to the direction of motion. Its in-plane axes are
    parallel-transported along the centreline (rotation-minimising frames: each ring's axes are the
    previous ring's, turned by the smallest rotation that takes the previous tangent to this one),
    so the rings never twist, whichever way the path turns. The first ring's first axis is +z
    projected on its plane (+x where the motion starts vertical). The ellipse is the covariance
    projected on the plane, parametrised through its Cholesky factor in those axes, which varies
    continuously along the path. Both ends are closed by triangle fans over the ring vertices, so
    the mesh is watertight.

    Parameters
    ----------
    mean : (T, 3) array, positions (finite)
    covariance : (T, 3, 3) array, position covariances (finite, symmetric positive definite)
    ring : int, vertices per cross-section (>= 3)
    n_sigma : float, ellipse scale in standard deviations

    Returns
    -------
    trimesh.Trimesh with ``T * ring`` vertices and ``2 * ring * (T - 1) + 2 * (ring - 2)`` faces.
    """
    mean = np.asarray(mean, dtype=float)
    covariance = np.asarray(covariance, dtype=float)
    T = mean.shape[0]
    if mean.shape != (T, 3) or covariance.shape != (T, 3, 3) or T < 2 or ring < 3:
        raise ValueError(
            f"flow_tube needs mean (T, 3), covariance (T, 3, 3), T >= 2, ring >= 3; "
            f"got {mean.shape}, {covariance.shape}, ring={ring}"
        )
    _check_inputs(mean, covariance)
    tangent = _unit_tangents(mean)
    u1 = _transported_normals(tangent)
    u2 = np.cross(tangent, u1)
    basis = np.stack([u1, u2], axis=2)  # (T, 3, 2)
    plane = np.swapaxes(basis, 1, 2) @ covariance @ basis  # (T, 2, 2), batched GEMMs
    factor = np.linalg.cholesky(0.5 * (plane + np.swapaxes(plane, 1, 2)))
    theta = np.linspace(0.0, 2.0 * np.pi, ring, endpoint=False)
    circle = np.stack([np.cos(theta), np.sin(theta)]) * n_sigma  # (2, R)
    offsets = np.swapaxes((basis @ factor) @ circle, 1, 2)  # (T, R, 3)
    vertices = (mean[:, None, :] + offsets).reshape(T * ring, 3)
    return trimesh.Trimesh(vertices=vertices, faces=_tube_faces(T, ring), process=False)


def _check_inputs(mean: np.ndarray, covariance: np.ndarray) -> None:
    """A ``ValueError`` naming the first step whose mean or covariance cannot make a ring."""
    finite = np.isfinite(mean).all(1) & np.isfinite(covariance).all((1, 2))
    if not finite.all():
        n = int(np.argmin(finite))
        raise ValueError(f"flow_tube: the mean or covariance at step {n} is not finite")
    symmetric = 0.5 * (covariance + np.swapaxes(covariance, 1, 2))
    scale = np.abs(symmetric).max((1, 2))
    asymmetric = np.abs(covariance - symmetric).max((1, 2)) > 1e-8 * scale
    smallest = _smallest_eigenvalue_bound(symmetric)
    unsure = ~(smallest > 1e-12 * scale)
    if unsure.any():  # the bound is loose: the exact smallest eigenvalue where it does not pass
        smallest[unsure] = np.linalg.eigvalsh(symmetric[unsure])[:, 0]
    bad = ~(smallest > 1e-12 * scale) | asymmetric
    if bad.any():
        n = int(np.argmax(bad))
        raise ValueError(
            f"flow_tube: the covariance at step {n} is not symmetric positive definite "
            f"(smallest eigenvalue {smallest[n]:.3g}); a tube needs a positive spread in every direction"
        )


def _smallest_eigenvalue_bound(symmetric: np.ndarray) -> np.ndarray:
    """A lower bound ``(T,)`` of the smallest eigenvalue of symmetric 3 x 3 matrices, or a
    non-positive value where they are not positive definite (``-inf``).

    Positive definite exactly when the leading minors are positive (Sylvester); then
    ``lambda_min = det / (lambda_mid lambda_max) >= det / trace^2``. Elementwise, far cheaper
    than a batched ``eigvalsh`` for the many steps where the bound already decides.
    """
    a, b, c = symmetric[:, 0, 0], symmetric[:, 1, 1], symmetric[:, 2, 2]
    ab, ac, bc = symmetric[:, 0, 1], symmetric[:, 0, 2], symmetric[:, 1, 2]
    minor = a * b - ab * ab
    det = a * (b * c - bc * bc) - ab * (ab * c - bc * ac) + ac * (ab * bc - b * ac)
    trace = a + b + c
    definite = (a > 0) & (minor > 0) & (det > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(definite, det / (trace * trace), -np.inf)


def _unit_tangents(mean: np.ndarray) -> np.ndarray:
    """Unit directions of motion ``(T, 3)``; where the mean stands still, the nearest moving one."""
    tangent = np.gradient(mean, axis=0)
    norm = np.linalg.norm(tangent, axis=1)
    moving = norm > 1e-6 * max(float(np.max(norm)), 1e-12)
    if not moving.any():
        return np.tile([1.0, 0.0, 0.0], (len(mean), 1))
    index = np.flatnonzero(moving)
    position = np.clip(np.searchsorted(index, np.arange(len(mean))), 0, len(index) - 1)
    before = index[np.maximum(position - 1, 0)]
    after = index[position]
    steps = np.arange(len(mean))
    nearest = np.where(np.abs(steps - before) < np.abs(after - steps), before, after)
    return tangent[nearest] / norm[nearest, None]


def _minimal_rotations(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations ``(n, 3, 3)`` taking unit vectors ``a`` to ``b`` (``(n, 3)`` each); a
    half turn about an axis normal to ``a`` where ``b = -a``."""
    v = np.cross(a, b)
    c = np.sum(a * b, axis=1)
    skew = np.zeros((len(a), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    skew = skew - np.swapaxes(skew, 1, 2)
    reverse = c < -1.0 + 1e-9
    safe = np.where(reverse, 1.0, 1.0 + c)
    rotation = np.eye(3) + skew + skew @ skew / safe[:, None, None]
    if reverse.any():
        helper = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        axis = np.cross(a, helper)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        half_turn = 2.0 * axis[:, :, None] * axis[:, None, :] - np.eye(3)
        rotation = np.where(reverse[:, None, None], half_turn, rotation)
    return rotation


def _transported_normals(tangent: np.ndarray) -> np.ndarray:
    """First in-plane axis of each ring ``(T, 3)``, parallel-transported from the first ring.

    The cumulative products of the per-step minimal rotations are a prefix scan (``log2 T``
    batched matrix products), so there is no loop over the steps.
    """
    T = len(tangent)
    up = np.array([0.0, 0.0, 1.0]) if abs(tangent[0, 2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    first = up - (up @ tangent[0]) * tangent[0]
    first /= np.linalg.norm(first)
    cumulative = np.concatenate([np.eye(3)[None], _minimal_rotations(tangent[:-1], tangent[1:])])
    shift = 1
    while shift < T:  # Hillis-Steele scan: cumulative[n] = R_n @ ... @ R_1
        cumulative[shift:] = cumulative[shift:] @ cumulative[:-shift]
        shift *= 2
    normal = cumulative @ first
    normal -= np.sum(normal * tangent, axis=1, keepdims=True) * tangent  # remove round-off drift
    return normal / np.linalg.norm(normal, axis=1, keepdims=True)


_FACES_CACHE: dict[tuple[int, int], np.ndarray] = {}


def _tube_faces(T: int, ring: int) -> np.ndarray:
    """Triangles of a closed tube of ``T`` rings of ``ring`` vertices, outward oriented."""
    key = (T, ring)
    faces = _FACES_CACHE.get(key)
    if faces is None:
        n = np.arange(T - 1)[:, None]
        r = np.arange(ring)[None, :]
        a = n * ring + r
        b = n * ring + (r + 1) % ring
        c = a + ring
        d = b + ring
        side = np.concatenate(
            [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
        )
        fan = np.arange(1, ring - 1)
        start = np.stack([np.zeros_like(fan), fan + 1, fan], -1)
        end = (T - 1) * ring + np.stack([np.zeros_like(fan), fan, fan + 1], -1)
        faces = np.concatenate([side, start, end]).astype(np.int64)
        _FACES_CACHE[key] = faces
    return faces
