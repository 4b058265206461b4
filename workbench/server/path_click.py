"""Clicking the reproduction's flow tube in the 3D scene sets the time to the nearest step.

viser 1.1.1's uPlot plots report no clicks (the page sends no message for them), and line
segments cannot be clicked; a mesh can. The tube surrounds the trajectory, so a click on it
arrives as a ray (origin and direction in the scene's coordinates): the step whose trajectory
point is nearest that ray is the one the user pointed at.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["nearest_step"]


def nearest_step(points: np.ndarray, ray_origin: Sequence[float], ray_direction: Sequence[float]) -> int:
    """Index of the point nearest to a ray (only the part in front of its origin counts).

    Parameters
    ----------
    points : (T, 3) the trajectory's scene points
    ray_origin, ray_direction : (3,) the click's ray (the direction need not be unit length)

    Returns
    -------
    int, the first index at the smallest distance.
    """
    points = np.asarray(points, dtype=float)
    origin = np.asarray(ray_origin, dtype=float)
    direction = np.asarray(ray_direction, dtype=float)
    norm = float(np.linalg.norm(direction))
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points must be (T, 3) with T >= 1, got shape {points.shape}")
    if not norm > 0 or not np.isfinite(norm):
        raise ValueError(f"the click's ray direction must be finite and non-zero, got {tuple(direction)}")
    direction = direction / norm
    offsets = points - origin
    along = np.clip(offsets @ direction, 0.0, None)
    distances = np.linalg.norm(offsets - along[:, None] * direction, axis=1)
    return int(np.argmin(distances))
