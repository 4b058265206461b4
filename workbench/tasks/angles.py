"""Angles of planar poses: wrapping to ``[-pi, pi)`` and the branch of a yaw nearest a reference
(modulo a frame's rotational symmetry)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TWO_PI", "nearest_angle_branch", "wrap_angle"]

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to ``[-pi, pi)`` (unchanged, bit for bit, when already inside)."""
    if -math.pi <= angle < math.pi:
        return float(angle)
    return float((angle + math.pi) % TWO_PI - math.pi)


def nearest_angle_branch(
    yaw: float | np.ndarray, reference: float | np.ndarray, period: float = TWO_PI
) -> float | np.ndarray:
    """``yaw + period * k`` with the integer ``k`` that brings it closest to ``reference``.

    Parameters
    ----------
    yaw, reference : float or arrays of the same shape (rad)
    period : float
        The frame's rotational symmetry: ``2 pi`` in general, ``pi`` for an ellipse.

    Returns
    -------
    float or array like ``yaw``, with ``|result - reference| <= period / 2``.
    """
    if isinstance(yaw, float) and isinstance(reference, float):  # a pose: skip numpy's set-up
        turns = (reference - yaw) / period
        if math.isfinite(turns):  # (round() refuses NaN and inf; numpy's path passes them on)
            return yaw + period * round(turns)  # half to even, as np.round
    yaw_a = np.asarray(yaw, dtype=float)
    k = np.round((np.asarray(reference, dtype=float) - yaw_a) / period)
    result = yaw_a + period * k
    return float(result) if result.ndim == 0 else result
