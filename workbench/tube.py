"""The flow tube of a reproduction (the paper's "probabilistic flow tube"): a trimesh mesh."""

from __future__ import annotations

import numpy as np
import trimesh

TUBE_RING = 16
"""Vertices per cross-section ring of the flow tube."""


def flow_tube(
    mean: np.ndarray, covariance: np.ndarray, ring: int = TUBE_RING, n_sigma: float = 1.0,
    *, validate: bool = True,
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
    validate : bool, check that ``mean`` and ``covariance`` are finite and the covariances
        symmetric positive definite (a ``ValueError`` naming the first bad step); False for
        covariances known to be (e.g. a block of a reproduction's, which were factorised)

    Returns
    -------
    trimesh.Trimesh with ``T * ring`` vertices and ``2 * ring * (T - 1) + 2 * (ring - 2)`` faces
    (:func:`tube_vertices` and :func:`tube_faces`).
    """
    vertices = tube_vertices(mean, covariance, ring, n_sigma, validate=validate)
    return trimesh.Trimesh(vertices=vertices, faces=tube_faces(len(vertices) // ring, ring), process=False)


def tube_vertices(
    mean: np.ndarray, covariance: np.ndarray, ring: int = TUBE_RING, n_sigma: float = 1.0,
    *, validate: bool = True, out: np.ndarray | None = None,
) -> np.ndarray:
    """The vertices ``(T * ring, 3)`` of :func:`flow_tube` (ring after ring), without the mesh:
    what a view updates when the tube changes and its topology (:func:`tube_faces`) stays.
    ``out`` is a ``(T * ring, 3)`` float array to write them into (reused; another shape or
    None: a new one); the other parameters are :func:`flow_tube`'s."""
    mean = np.asarray(mean, dtype=float)
    covariance = np.asarray(covariance, dtype=float)
    T = mean.shape[0]
    if mean.shape != (T, 3) or covariance.shape != (T, 3, 3) or T < 2 or ring < 3:
        raise ValueError(
            f"flow_tube needs mean (T, 3), covariance (T, 3, 3), T >= 2, ring >= 3; "
            f"got {mean.shape}, {covariance.shape}, ring={ring}"
        )
    if validate:
        _check_inputs(mean, covariance)
    tangent = _unit_tangents(mean)
    u1 = _transported_normals(tangent)
    u2 = _cross(tangent, u1)
    basis = np.stack([u1, u2], axis=2)  # (T, 3, 2)
    plane = np.swapaxes(basis, 1, 2) @ covariance @ basis  # (T, 2, 2), batched GEMMs
    factor = _cholesky_2x2(plane)
    circle = _circle(ring) * n_sigma  # (2, R)
    offsets = np.swapaxes((basis @ factor) @ circle, 1, 2)  # (T, R, 3)
    if out is None or out.shape != (T * ring, 3) or out.dtype != np.float64:
        out = np.empty((T * ring, 3))
    np.add(mean[:, None, :], offsets, out=out.reshape(T, ring, 3))
    return out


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
    tangent = np.empty_like(mean)  # np.gradient's differences, without its generic set-up
    tangent[1:-1] = 0.5 * (mean[2:] - mean[:-2])
    tangent[0], tangent[-1] = mean[1] - mean[0], mean[-1] - mean[-2]
    norm = np.linalg.norm(tangent, axis=1)
    moving = norm > 1e-6 * max(float(np.max(norm)), 1e-12)
    if moving.all():
        return tangent / norm[:, None]
    if not moving.any():
        return np.tile([1.0, 0.0, 0.0], (len(mean), 1))
    index = np.flatnonzero(moving)
    position = np.clip(np.searchsorted(index, np.arange(len(mean))), 0, len(index) - 1)
    before = index[np.maximum(position - 1, 0)]
    after = index[position]
    steps = np.arange(len(mean))
    nearest = np.where(np.abs(steps - before) < np.abs(after - steps), before, after)
    return tangent[nearest] / norm[nearest, None]


def _cholesky_2x2(plane: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors ``(T, 2, 2)`` of symmetric positive definite ``(T, 2, 2)`` matrices
    (the average of ``plane`` and its transpose), in closed form: ``l00 = sqrt(p00)``,
    ``l10 = p10 / l00``, ``l11 = sqrt(p11 - l10^2)``. The planes are projections of covariances
    that are positive definite (checked by :func:`_check_inputs`, or factorised by the caller with
    ``validate=False``), so the roots are of positive numbers."""
    p00, p11 = plane[:, 0, 0], plane[:, 1, 1]
    p10 = 0.5 * (plane[:, 1, 0] + plane[:, 0, 1])
    factor = np.zeros_like(plane)
    factor[:, 0, 0] = l00 = np.sqrt(p00)
    factor[:, 1, 0] = l10 = p10 / l00
    factor[:, 1, 1] = np.sqrt(np.maximum(p11 - l10 * l10, 0.0))
    return factor


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of ``(n, 3)`` arrays (``np.cross`` costs ten times more at n = 200)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products ``(n,)`` of ``(n, 3)`` arrays."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _unit_perpendiculars(tangent: np.ndarray) -> np.ndarray:
    """A unit vector ``(T, 3)`` normal to each unit tangent: +z projected on the normal plane, or
    +x where the tangent is within 26 degrees of vertical."""
    axis = np.where(np.abs(tangent[:, 2:]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    normal = axis - _dot(axis, tangent)[:, None] * tangent
    return normal / np.linalg.norm(normal, axis=1, keepdims=True)


def _rotate_minimally(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R v`` for the smallest rotations ``R`` taking unit vectors ``a`` to ``b`` (all
    ``(n, 3)``): Rodrigues' ``c v + k x v + k (k . v) / (1 + c)``, ``k = a x b``, ``c = a . b``;
    a half turn about an axis normal to ``a`` where ``b = -a``."""
    k = _cross(a, b)
    c = _dot(a, b)
    reverse = c < -1.0 + 1e-9
    safe = np.where(reverse, 1.0, 1.0 + c)
    rotated = c[:, None] * v + _cross(k, v) + k * (_dot(k, v) / safe)[:, None]
    if reverse.any():
        helper = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        axis = _cross(a, helper)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        half_turn = 2.0 * _dot(axis, v)[:, None] * axis - v
        rotated = np.where(reverse[:, None], half_turn, rotated)
    return rotated


def _transported_normals(tangent: np.ndarray) -> np.ndarray:
    """First in-plane axis of each ring ``(T, 3)``, parallel-transported from the first ring.

    Each ring's axis is written as an angle ``phi_n`` in the ring's own reference axes ``r_n``,
    ``s_n = t_n x r_n`` (:func:`_unit_perpendiculars`): ``u_n = cos(phi_n) r_n + sin(phi_n) s_n``.
    A minimal rotation maps ``r_n`` to ``cos(delta_n) r_{n+1} + sin(delta_n) s_{n+1}`` and
    ``s_n`` to the same turned by a quarter, so transporting ``u_n`` adds ``delta_n`` to its
    angle: ``phi`` is a cumulative sum, with no loop over the steps and no drift out of the plane.
    """
    up = np.array([0.0, 0.0, 1.0]) if abs(tangent[0, 2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    first = up - (up @ tangent[0]) * tangent[0]
    first /= np.linalg.norm(first)
    reference = _unit_perpendiculars(tangent)
    side = _cross(tangent, reference)
    moved = _rotate_minimally(tangent[:-1], tangent[1:], reference[:-1])
    delta = np.arctan2(_dot(moved, side[1:]), _dot(moved, reference[1:]))
    phi = np.empty(len(tangent))
    phi[0] = np.arctan2(first @ side[0], first @ reference[0])
    np.cumsum(delta, out=phi[1:])
    phi[1:] += phi[0]
    return np.cos(phi)[:, None] * reference + np.sin(phi)[:, None] * side


_CIRCLES: dict[int, np.ndarray] = {}


def _circle(ring: int) -> np.ndarray:
    """``(cos, sin)`` of ``ring`` angles evenly around the unit circle, ``(2, ring)`` (cached)."""
    circle = _CIRCLES.get(ring)
    if circle is None:
        theta = np.linspace(0.0, 2.0 * np.pi, ring, endpoint=False)
        circle = _CIRCLES[ring] = np.stack([np.cos(theta), np.sin(theta)])
        circle.setflags(write=False)
    return circle


_FACES_CACHE: dict[tuple[int, int], np.ndarray] = {}


def tube_faces(T: int, ring: int) -> np.ndarray:
    """Triangles ``(2 ring (T - 1) + 2 (ring - 2), 3)`` of a closed tube of ``T`` rings of
    ``ring`` vertices, outward oriented (built once per shape and shared: read-only)."""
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
        faces.setflags(write=False)
        _FACES_CACHE[key] = faces
    return faces
