"""Pure geometry for the scene: quaternions of planar poses, ellipses, segments, simple meshes.

Nothing here knows about viser or the model; every function returns numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np

WHITE = np.array([255.0, 255.0, 255.0])


def yaw_to_wxyz(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion ``(w, x, y, z)`` of a rotation by ``yaw`` (rad) about +z."""
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


def wxyz_to_yaw(wxyz) -> float:
    """Rotation about +z of a quaternion ``(w, x, y, z)`` (its yaw, rad, in ``(-pi, pi]``)."""
    w, x, y, z = (float(v) for v in wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def faded(color, amount: float = 0.7) -> tuple[int, int, int]:
    """``color`` (RGB 0-255) blended towards white by ``amount`` (0 = unchanged)."""
    c = np.asarray(color, dtype=float)
    return tuple(int(round(v)) for v in c + (WHITE - c) * amount)


def css(color, alpha: float = 1.0) -> str:
    """CSS ``rgba(...)`` of an RGB 0-255 colour (for uPlot)."""
    r, g, b = (int(v) for v in color)
    return f"rgba({r}, {g}, {b}, {alpha:g})"


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """Consecutive segments of a polyline ``(N, 3)`` as ``(N - 1, 2, 3)``."""
    points = np.asarray(points, dtype=float)
    return np.stack([points[:-1], points[1:]], axis=1)


def orientation_segments(
    mean: np.ndarray, every: int = 5, half_length: float = 0.03
) -> np.ndarray:
    """Broom-orientation segments along a trajectory (paper Fig. 4).

    Parameters
    ----------
    mean : (T, 4) array, ``x, y, z, angle`` per step
    every : int, one segment every ``every`` steps
    half_length : float, metres

    Returns
    -------
    (ceil(T / every), 2, 3) array of segments centred on the trajectory, along the angle.
    """
    sample = np.asarray(mean, dtype=float)[::every]
    direction = np.stack(
        [np.cos(sample[:, 3]), np.sin(sample[:, 3]), np.zeros(len(sample))], axis=1
    )
    centre = sample[:, :3]
    return np.stack([centre - half_length * direction, centre + half_length * direction], axis=1)


def ellipse_outline(
    means: np.ndarray, covariances: np.ndarray, n_sigma: float = 1.0, n_points: int = 32
) -> np.ndarray:
    """Horizontal ``n_sigma`` ellipses of Gaussians as line segments.

    Parameters
    ----------
    means : (K, 3) array, centres (x, y, z)
    covariances : (K, 2, 2) array, xy covariances
    n_sigma : float
    n_points : int, segments per ellipse

    Returns
    -------
    (K * n_points, 2, 3) array
    """
    means = np.asarray(means, dtype=float)
    cov = np.asarray(covariances, dtype=float)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    w, v = np.linalg.eigh(cov)
    radii = n_sigma * np.sqrt(np.clip(w, 0.0, None))  # (K, 2)
    theta = np.linspace(0.0, 2.0 * np.pi, n_points + 1)
    circle = np.stack([np.cos(theta), np.sin(theta)])  # (2, n+1)
    xy = np.einsum("kij,kj,jn->kni", v, radii, circle)  # (K, n+1, 2)
    z = np.broadcast_to(means[:, None, 2:3], (*xy.shape[:2], 1))
    ring = np.concatenate([xy + means[:, None, :2], z], axis=2)  # (K, n+1, 3)
    return np.stack([ring[:, :-1], ring[:, 1:]], axis=2).reshape(-1, 2, 3)


def closed_outline_segments(points: np.ndarray, n_dashes: int | None = None) -> np.ndarray:
    """Segments of the closed polygon ``points`` ``(N, 3)``: all ``N`` edges, or ``n_dashes``
    equal dashes (with equal gaps) spread evenly along its length.

    Returns
    -------
    ``(N, 2, 3)`` array, or ``(n_dashes, 2, 3)`` when dashed (a dash's two ends lie on the
    polygon; it is the chord between them).
    """
    points = np.asarray(points, dtype=float)
    closed = np.concatenate([points, points[:1]])
    if n_dashes is None:
        return polyline_segments(closed)
    if n_dashes < 1:
        raise ValueError(f"n_dashes must be at least 1, got {n_dashes}")
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    ends = np.linspace(0.0, arc[-1], 2 * n_dashes + 1)[:-1].reshape(n_dashes, 2)
    sample = np.stack([np.interp(ends, arc, closed[:, i]) for i in range(3)], axis=-1)
    return sample  # (n_dashes, 2, 3)


def rectangle_points(x0: float, x1: float, y0: float, y1: float, z: float = 0.0) -> np.ndarray:
    """The corners ``(4, 3)`` of an axis-aligned rectangle, counter-clockwise."""
    return np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=float)


def sigma_semi_axes(covariances: np.ndarray) -> np.ndarray:
    """1-sigma semi-axes ``(K, 2)`` (smaller first) of 2-D Gaussians with ``(K, 2, 2)``
    covariances."""
    cov = np.asarray(covariances, dtype=float)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return np.sqrt(np.clip(np.linalg.eigvalsh(cov), 0.0, None))
