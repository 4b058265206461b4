"""How a task's frames and its tool are drawn. A frame is drawn from the glyph its task gives
(:class:`workbench.tasks.glyph.Glyph`: parts, outline, axes, label height), whatever the task;
the tool too, from the task's tool glyph (the dust task's broom, a marker with a heading tick
elsewhere). Sizes are the glyph's times
:func:`scene_scale`, so a task whose workspace is ten times larger gets glyphs ten times larger.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.server import geometry
from workbench.tasks.glyph import REFERENCE_EXTENT, TOOL_COLOR, Glyph, glyph_mesh, glyph_meshes
from workbench.tasks.task import FrameSpec, Task

__all__ = ["FrameGlyph", "add_fixed_frame", "add_frame_glyph", "add_tool", "scene_scale"]

LIFT = 0.002  # drawn shapes sit this far above the surface (m, scaled)
OUTLINE_DASHES = 14  # dashes of an unobserved frame's outline
LINE_THICKNESS = 0.004  # pixels-ish thickness of frame lines (viser line width units)


def scene_scale(task: Task) -> float:
    """Size of glyphs relative to their data's: the workspace's larger side over
    :data:`~workbench.tasks.glyph.REFERENCE_EXTENT`."""
    (x0, x1), (y0, y1) = task.workspace
    return max(x1 - x0, y1 - y0) / REFERENCE_EXTENT


@dataclass
class FrameGlyph:
    """The scene handles of one movable frame, children of its gizmo node.

    Attributes
    ----------
    shape : the filled shape (faded while the frame is not observed)
    outline : dashed outline, shown only while the frame is not observed (None without one)
    axis : the glyph's axis segments (None without any)
    label : the frame's 3D label
    color : (3,) the frame's colour
    n_axis_segments : segments of ``axis`` (1 under a gizmo)
    """

    shape: Any
    outline: Any
    axis: Any
    label: Any
    color: tuple[int, int, int]
    n_axis_segments: int = 1

    def axis_colors(self, seen: bool) -> np.ndarray:
        """Colours of the axis segments: the frame's colour, faded while not observed."""
        color = self.color if seen else geometry.faded(self.color, 0.5)
        if self.n_axis_segments == 1:
            return np.array(color, np.uint8)
        return np.broadcast_to(np.array(color, np.uint8), (self.n_axis_segments, 2, 3)).copy()


def _axis_points(glyph: Glyph, scale: float, z: float, under_gizmo: bool) -> np.ndarray:
    """The glyph's axis segments ``(S, 2, 3)`` at height ``z``; under a gizmo, only the first
    axis's part behind the origin (``-x``)."""
    if not glyph.axes:
        return np.zeros((0, 2, 3))
    points = np.array([[[x * scale, y * scale, z] for x, y in seg] for seg in glyph.axes])
    if under_gizmo:  # one segment: from the axis's far end behind the origin to the origin
        far = max(abs(points[0, 0, 0]), abs(points[0, 1, 0]))
        points = np.array([[[-far, 0.0, z], [0.0, 0.0, z]]])
    return points


def add_frame_glyph(
    scene: Any, path: str, spec: FrameSpec, scale: float, under_gizmo: bool = False
) -> FrameGlyph:
    """Draw frame ``spec`` under the scene node ``path`` (its gizmo), in its own coordinates, from
    its glyph's data (:class:`workbench.tasks.glyph.Glyph`): the mesh of its parts, the dashed
    outline shown while it is not observed, its axes and its label.

    With ``under_gizmo`` the frame's own axis is drawn only behind its origin (``-x``): the
    gizmo's arrows already show the frame's +x and +y, and an axis drawn under them hides which
    is the handle (a red arrow on a red axis).
    """
    glyph: Glyph = spec.glyph
    color = tuple(int(c) for c in spec.color)
    lift = LIFT * scale
    vertices, faces = glyph_mesh(glyph, scale)
    shape = scene.add_mesh_simple(
        f"{path}/shape", vertices, faces, color=color, flat_shading=True, side="double"
    )
    outline = None
    if glyph.outline:
        rim = np.array([[x * scale, y * scale, 2 * lift] for x, y in glyph.outline])
        outline = scene.add_line_segments(
            f"{path}/not_observed_outline",
            geometry.closed_outline_segments(rim, n_dashes=OUTLINE_DASHES),
            colors=color, thickness=LINE_THICKNESS, visible=False,
        )
    axis_points = _axis_points(glyph, scale, 2 * lift, under_gizmo)
    result = FrameGlyph(
        shape=shape,
        outline=outline,
        axis=None,
        label=scene.add_label(f"{path}/label", spec.name, position=(0.0, 0.0, glyph.label_height * scale)),
        color=color,
        n_axis_segments=max(len(axis_points), 1),
    )
    if len(axis_points):
        result.axis = scene.add_line_segments(
            f"{path}/principal_axis", axis_points, colors=result.axis_colors(True),
            thickness=LINE_THICKNESS,
        )
    return result


def add_fixed_frame(scene: Any, spec: FrameSpec, pose: tuple[float, float, float],
                    height: float, scale: float) -> Any:
    """Draw a fixed frame (not movable, always observed) at ``pose``; returns its shape handle."""
    x, y, yaw = pose
    scene.add_frame(
        f"/{spec.name}", show_axes=False, position=(x, y, height), wxyz=geometry.yaw_to_wxyz(yaw)
    )
    return add_frame_glyph(scene, f"/{spec.name}", spec, scale).shape


def add_tool(scene: Any, task: Task, scale: float) -> Any:
    """Draw the tool (the reproduced output) at ``/tool`` from the task's tool glyph: its parts
    (one mesh per colour, ``/tool/part_0`` ..) and, when the task has a heading, the glyph's
    first axis as the heading tick (``/tool/heading``, along the node's x axis). Returns the node
    handle (its position and wxyz are the tool's pose)."""
    node = scene.add_frame("/tool", show_axes=False)
    for i, (color, vertices, faces) in enumerate(glyph_meshes(task.tool, TOOL_COLOR, scale)):
        scene.add_mesh_simple(f"/tool/part_{i}", vertices, faces, color=color, flat_shading=True)
    if task.heading_dim is not None and task.tool.axes:
        (x0, y0), (x1, y1) = task.tool.axes[0]
        tick = np.array([[[x0, y0, 0.0], [x1, y1, 0.0]]]) * scale
        scene.add_line_segments("/tool/heading", tick, colors=TOOL_COLOR, thickness=LINE_THICKNESS)
    return node
