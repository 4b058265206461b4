"""Where a client's camera frames the workspace, for the shape of its canvas.

The initial camera (:func:`workbench.server.scene.camera_for`) frames the workspace on a canvas of
:data:`REFERENCE_ASPECT`; a narrower canvas steps back until the workspace fits its width.

A portrait canvas (narrower than :data:`PORTRAIT_ASPECT`) is a phone-sized window: below 576 px
viser shows the controls as a bottom sheet over the canvas, up to 60 % of its height on the
right. The server cannot see the window's CSS width (the canvas size it gets includes an
adaptive device-pixel ratio), only the canvas's aspect, so every portrait canvas frames the
workspace in its top :data:`FREE_BAND`, clear of the sheet: the camera steps back until the
workspace fits the band and moves down along its screen's up direction so that the workspace's
centre sits in the band's middle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["FREE_BAND", "PORTRAIT_ASPECT", "REFERENCE_ASPECT", "framed_camera"]

REFERENCE_ASPECT = 1.1
"""Canvas width / height the initial camera frames the workspace for."""
PORTRAIT_ASPECT = 0.75
"""A canvas narrower than this (width / height) is framed in its top :data:`FREE_BAND`."""
FREE_BAND = 0.4
"""Fraction of a portrait canvas's height, from the top, that viser's bottom sheet leaves free."""


def framed_camera(
    look_at: Sequence[float], position: Sequence[float], aspect: float, fov: float,
    up: Sequence[float] = (0.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """``(look_at, position)`` (3,) each, framing for a canvas of ``aspect`` what the camera at
    ``position`` looking at ``look_at`` frames on a canvas of :data:`REFERENCE_ASPECT`.

    Parameters
    ----------
    look_at, position : (3,) the reference camera
    aspect : canvas width / height (> 0)
    fov : the camera's vertical field of view (rad, in (0, pi))
    up : (3,) the scene's up direction
    """
    if not (aspect > 0 and math.isfinite(aspect)):
        raise ValueError(f"canvas aspect must be positive and finite, got {aspect}")
    if not 0 < fov < math.pi:
        raise ValueError(f"field of view must be between 0 and pi rad, got {fov}")
    look_at = np.asarray(look_at, dtype=float)
    position = np.asarray(position, dtype=float)
    portrait = aspect < PORTRAIT_ASPECT
    factor = max(1.0, REFERENCE_ASPECT / aspect, 1.0 / FREE_BAND if portrait else 1.0)
    position = look_at + (position - look_at) * factor
    if not portrait:
        return look_at, position
    distance = float(np.linalg.norm(look_at - position))
    forward = (look_at - position) / distance
    right = np.cross(forward, np.asarray(up, dtype=float))
    right /= np.linalg.norm(right)
    screen_up = np.cross(right, forward)
    # the band's middle is (1 - FREE_BAND) of the half-height above the canvas centre
    shift = (1.0 - FREE_BAND) * distance * math.tan(fov / 2) * screen_up
    return look_at - shift, position - shift
