"""Keep one client's camera framing the workspace for the shape of its canvas.

The server's initial camera (:func:`workbench.server.scene.camera_for`) is shared by every client,
so it cannot suit every canvas: each client is framed again (:func:`~workbench.server.framing.framed_camera`)
once its canvas size is known and whenever that size changes.

viser's page re-applies the initial camera by itself, in a React effect that runs when the initial
camera's messages or the scene root's orientation arrive. On a loaded machine that effect can run
*after* the server's framing and undo it, and the canvas size is unchanged then, so a framing keyed
on the size alone would leave a phone-sized window showing part of the table for good. A report of
the camera sitting at the unframed initial pose is therefore framed again as well. Orbiting moves the
camera off that pose, so orbiting alone never re-frames.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from workbench.server.framing import REFERENCE_ASPECT, framed_camera
from workbench.server.scene import camera_for
from workbench.tasks.task import Task

__all__ = ["DEFAULT_FOV", "POSE_TOLERANCE", "ClientCamera"]

DEFAULT_FOV = math.radians(75.0)
"""viser's camera's vertical field of view (rad), before the client reports its own."""
POSE_TOLERANCE = 1e-3
"""A reported camera within this fraction of its viewing distance of the unframed pose is at it
(the page reports in float32 and rounds)."""


class ClientCamera:
    """The framing of one client's camera.

    Parameters
    ----------
    camera : the client's ``viser.CameraHandle`` (``None``, or a handle without ``on_update``,
        e.g. a ``ViserServer`` standing in for a client in scripts: nothing is framed)
    task : returns the task whose workspace is framed (the session's current one)
    closed : returns True once the client has gone; no framing after that
    """

    def __init__(self, camera: Any, task: Callable[[], Task], closed: Callable[[], bool]) -> None:
        self.camera = camera
        self._task = task
        self._closed = closed
        self._framed_size: tuple[int, int] | None = None
        self._lock = threading.Lock()

    def poses(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """``((look_at, position), (framed_look_at, framed_position))``, (3,) each: the unframed
        initial camera of the task and its framing for this client's canvas."""
        look_at, position = np.array(camera_for(self._task()), dtype=float)
        aspect = float(getattr(self.camera, "aspect", REFERENCE_ASPECT) or REFERENCE_ASPECT)
        fov = float(getattr(self.camera, "fov", 0.0) or DEFAULT_FOV)
        # a narrower canvas steps back; a portrait one keeps the workspace above the controls
        return (look_at, position), framed_camera(look_at, position, aspect, fov)

    def reset(self) -> None:
        """Put the camera on the framed workspace (also the "Reset view" button)."""
        if self.camera is not None:
            self._move_to(self.poses()[1])

    def follow(self) -> None:
        """Frame the camera now if the client has reported its canvas, and again at each report
        of a new canvas size or of the unframed initial pose."""
        if self.camera is None or not hasattr(self.camera, "on_update"):
            return
        self.camera.on_update(lambda _camera: self.frame_if_needed())
        try:
            self.camera.aspect  # noqa: B018 -- raises until the client reported its canvas
        except AssertionError:
            return
        self.frame_if_needed()

    def frame_if_needed(self) -> bool:
        """Frame the camera if the client reports a canvas size not framed yet, or the unframed
        initial pose while the framing differs from it; True if it did. viser runs camera
        callbacks on a thread pool, so two reports may get here at once: the lock keeps one
        framing per report."""
        with self._lock:
            if self._closed():
                return False
            size = (int(self.camera.image_width), int(self.camera.image_height))
            unframed, framed = self.poses()
            tolerance = POSE_TOLERANCE * float(np.linalg.norm(unframed[1] - unframed[0]))
            reported = (self.camera.look_at, self.camera.position)
            at_unframed = _same_pose(reported, unframed, tolerance) and not _same_pose(
                framed, unframed, tolerance
            )
            if size == self._framed_size and not at_unframed:
                return False
            self._framed_size = size
            self._move_to(framed)
            return True

    def _move_to(self, pose: tuple[np.ndarray, np.ndarray]) -> None:
        look_at, position = pose
        self.camera.position = tuple(position)
        self.camera.look_at = tuple(look_at)


def _same_pose(a: tuple, b: tuple, tolerance: float) -> bool:
    """Whether camera poses ``a`` and ``b`` (``(look_at, position)``, (3,) each) agree within
    ``tolerance`` in every coordinate."""
    return all(np.allclose(np.asarray(u, dtype=float), v, atol=tolerance) for u, v in zip(a, b, strict=True))
