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

    Each cross-section lies in the plane normal to the direction of motion (``up`` = +z projected
    on that plane, +x where the motion is vertical); its ellipse is the covariance projected on
    that plane. The cross-section is parametrised through a Cholesky factor, which varies
    continuously along the path, so the tube does not twist. Both ends are closed by triangle
    fans over the ring vertices, so the mesh is watertight.

    Parameters
    ----------
    mean : (T, 3) array, positions
    covariance : (T, 3, 3) array, position covariances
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
    tangent = np.gradient(mean, axis=0)
    norm = np.linalg.norm(tangent, axis=1)
    scale = max(float(np.max(norm)), 1e-12)
    moving = norm > 1e-6 * scale
    if not moving.any():
        tangent = np.tile([1.0, 0.0, 0.0], (T, 1))
    else:
        # Where the mean stands still, use the direction of the nearest moving step.
        index = np.flatnonzero(moving)
        nearest = index[np.clip(np.searchsorted(index, np.arange(T)), 0, len(index) - 1)]
        tangent = tangent[nearest] / norm[nearest, None]
    up = np.tile([0.0, 0.0, 1.0], (T, 1))
    vertical = np.abs(tangent[:, 2]) > 0.95
    up[vertical] = [1.0, 0.0, 0.0]
    u1 = up - np.sum(up * tangent, axis=1, keepdims=True) * tangent
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = np.cross(tangent, u1)
    basis = np.stack([u1, u2], axis=2)  # (T, 3, 2)
    plane = np.einsum("tai,tab,tbj->tij", basis, covariance, basis)
    plane = 0.5 * (plane + np.swapaxes(plane, 1, 2)) + 1e-12 * np.eye(2)
    try:
        factor = np.linalg.cholesky(plane)
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(plane)
        plane = np.einsum("tij,tj,tkj->tik", v, np.clip(w, 1e-12, None), v)
        factor = np.linalg.cholesky(plane)
    theta = np.linspace(0.0, 2.0 * np.pi, ring, endpoint=False)
    circle = np.stack([np.cos(theta), np.sin(theta)])  # (2, R)
    offsets = np.einsum("tai,tij,jr->tra", basis, factor, circle) * n_sigma
    vertices = (mean[:, None, :] + offsets).reshape(T * ring, 3)
    return trimesh.Trimesh(vertices=vertices, faces=_tube_faces(T, ring), process=False)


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
