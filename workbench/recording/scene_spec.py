"""What the rerun recording draws of a session's task: frames (colour, glyph), the table or the
workspace rectangle, the tool, the output columns that are positions and heading, the camera;
read from the session's task description (:class:`workbench.tasks.task.Task`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.tasks.glyph import Glyph


@dataclass(frozen=True)
class SceneSpec:
    """The drawing of one task (see :func:`scene_spec`)."""

    frame_names: tuple[str, ...]
    colors: dict[str, tuple[int, int, int]]
    glyphs: dict[str, Glyph]
    """How each frame is drawn (:class:`workbench.tasks.glyph.Glyph`, the task's data)."""
    workspace: tuple[tuple[float, float], tuple[float, float]]
    """``((x0, x1), (y0, y1))`` of the table or the workspace rectangle."""
    surface_height: float
    has_table: bool
    tool: Glyph
    """How the tool is drawn (the task's tool glyph)."""
    time_range: tuple[float, float]
    position_dims: tuple[int, ...]
    """Output columns holding x, y (and z)."""
    heading_dim: int | None
    """Output column holding the tool's heading about z (rad), or None."""

    def position(self, outputs: np.ndarray) -> np.ndarray:
        """Points ``(N, 3)`` of outputs ``(N, D)``: z is the surface height when the task is 2-D."""
        outputs = np.asarray(outputs, dtype=float)
        out = np.full((outputs.shape[0], 3), float(self.surface_height))
        for axis, dim in enumerate(self.position_dims[:3]):
            out[:, axis] = outputs[:, dim]
        return out

    def heading(self, outputs: np.ndarray) -> np.ndarray | None:
        """The tool's heading ``(N,)`` (rad) of outputs ``(N, D)``, or None without one."""
        if self.heading_dim is None:
            return None
        return np.asarray(outputs, dtype=float)[:, self.heading_dim]

    @property
    def size(self) -> float:
        """The larger side of the workspace (scene units): scales glyphs and the camera."""
        (x0, x1), (y0, y1) = self.workspace
        return float(max(x1 - x0, y1 - y0))

    def camera(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """``(position, look_target)`` of the workbench's initial camera: from behind the robot
        base (the origin, at -x) and above, looking at the workspace centre moved a little
        towards the base (the dust table's 1.2 m gives the workbench's (-0.85, 0, 1.65) m)."""
        (x0, x1), (y0, y1) = self.workspace
        size = self.size
        target = ((x0 + x1) / 2 - 0.058 * size, (y0 + y1) / 2, float(self.surface_height))
        offset = (-0.708 * size, 0.0, 1.375 * size)
        position = tuple(t + o for t, o in zip(target, offset, strict=True))
        return position, target


def scene_spec(session: Any) -> SceneSpec:
    """The :class:`SceneSpec` of ``session``, from its task description (``session.task``)."""
    return _from_task(session.task)


def _from_task(task: Any) -> SceneSpec:
    frames = tuple(task.frames)
    return SceneSpec(
        frame_names=tuple(f.name for f in frames),
        colors={f.name: tuple(int(c) for c in f.color) for f in frames},
        glyphs={f.name: f.glyph for f in frames},
        workspace=tuple(tuple(float(v) for v in side) for side in task.workspace),
        surface_height=float(task.surface_height),
        has_table=bool(task.has_table),
        tool=task.tool,
        time_range=(float(task.time_range[0]), float(task.time_range[1])),
        position_dims=tuple(int(d) for d in task.position_dims),
        heading_dim=None if task.heading_dim is None else int(task.heading_dim),
    )
