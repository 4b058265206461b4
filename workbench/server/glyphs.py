"""How a task's frames and its tool are drawn: the dust task's shapes (robot base puck, dust pan,
dust-area ellipse, broom) or, for any other task, plain frame axes and a marker with a heading
tick. Sizes are the dust task's (metres) times :func:`scene_scale`, so a task whose workspace is
ten times larger gets glyphs ten times larger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.server import geometry
from workbench.tasks.task import FrameSpec, Task

__all__ = ["FrameGlyph", "add_fixed_frame", "add_frame_glyph", "add_tool", "scene_scale"]

REFERENCE_EXTENT = 1.2
"""The larger side of the dust table (m): the extent at which :func:`scene_scale` is 1."""
DUST_AXES = (0.07, 0.035)  # semi-axes of a dust area (m), the long one is its principal axis
ROBOT_BASE = (0.05, 0.03)  # radius, height (m) of the robot base puck
FRAME_DOT = 0.025  # radius of a plain frame's disc (m, scaled)
FRAME_AXES = (0.11, 0.06)  # lengths of a plain frame's x and y axes (m, scaled)
MARKER_RADIUS = 0.018  # the marker tool's sphere (m, scaled)
MARKER_TICK = 0.06  # length of the marker's heading tick (m, scaled)
LIFT = 0.002  # drawn shapes sit this far above the surface (m, scaled)
OUTLINE_DASHES = 14  # dashes of an unobserved frame's outline
LINE_THICKNESS = 0.004  # pixels-ish thickness of frame lines (viser line width units)


def scene_scale(task: Task) -> float:
    """Size of glyphs relative to the dust task's: the workspace's larger side over 1.2 m."""
    (x0, x1), (y0, y1) = task.workspace
    return max(x1 - x0, y1 - y0) / REFERENCE_EXTENT


@dataclass
class FrameGlyph:
    """The scene handles of one movable frame, children of its gizmo node.

    Attributes
    ----------
    shape : the filled shape (faded while the frame is not observed)
    outline : dashed outline, shown only while the frame is not observed
    axis : the principal axis (dust) or the x and y axes (plain frames)
    label : the frame's 3D label
    color : (3,) the frame's colour
    n_axis_segments : segments of ``axis`` (1 for the dust shapes and under a gizmo, 2 for plain
        axes)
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


def add_frame_glyph(
    scene: Any, path: str, spec: FrameSpec, scale: float, under_gizmo: bool = False
) -> FrameGlyph:
    """Draw frame ``spec`` under the scene node ``path`` (its gizmo), in its own coordinates.

    With ``under_gizmo`` the frame's own axis is drawn only behind its origin (``-x``): the
    gizmo's arrows already show the frame's +x and +y, and an axis drawn under them hides which
    is the handle (a red arrow on dust_1's red axis).
    """
    color = tuple(int(c) for c in spec.color)
    lift = LIFT * scale
    if spec.glyph == "dust_pan":
        pan = geometry.dust_pan_mesh()
        shape = scene.add_mesh_simple(
            f"{path}/shape", pan.vertices * scale, pan.faces, color=color, flat_shading=True
        )
        half = 0.16 * scale
        outline = geometry.dust_pan_footprint(z=2 * lift / scale) * scale
        axis_points = np.array([[[-half, 0.0, 2 * lift], [half, 0.0, 2 * lift]]])
    elif spec.glyph == "dust_area":
        a, b = (v * scale for v in DUST_AXES)
        vertices, faces = geometry.ellipse_disc(a, b, z=lift)
        shape = scene.add_mesh_simple(f"{path}/shape", vertices, faces, color=color, side="double")
        half = a * 1.6
        outline = geometry.ellipse_points(a, b, z=2 * lift)
        axis_points = np.array([[[-half, 0.0, 2 * lift], [half, 0.0, 2 * lift]]])
    else:  # a plain frame: a small disc with its x axis (long) and y axis (short)
        r = FRAME_DOT * scale
        vertices, faces = geometry.ellipse_disc(r, r, z=lift)
        shape = scene.add_mesh_simple(f"{path}/shape", vertices, faces, color=color, side="double")
        outline = geometry.ellipse_points(1.6 * r, 1.6 * r, z=2 * lift)
        lx, ly = (v * scale for v in FRAME_AXES)
        axis_points = np.array(
            [[[0.0, 0.0, 2 * lift], [lx, 0.0, 2 * lift]], [[0.0, 0.0, 2 * lift], [0.0, ly, 2 * lift]]]
        )
    if under_gizmo:  # one segment: from the axis's far end behind the origin to the origin
        axis_points = np.array([[axis_points[0, 1] * [-1.0, 1.0, 1.0], [0.0, 0.0, 2 * lift]]])
    glyph = FrameGlyph(
        shape=shape,
        outline=scene.add_line_segments(
            f"{path}/not_observed_outline",
            geometry.closed_outline_segments(outline, n_dashes=OUTLINE_DASHES),
            colors=color, thickness=LINE_THICKNESS, visible=False,
        ),
        axis=None,
        label=scene.add_label(f"{path}/label", spec.name, position=(0.0, 0.0, 0.08 * scale)),
        color=color,
        n_axis_segments=len(axis_points),
    )
    glyph.axis = scene.add_line_segments(
        f"{path}/principal_axis", axis_points, colors=glyph.axis_colors(True),
        thickness=LINE_THICKNESS,
    )
    return glyph


def add_fixed_frame(scene: Any, spec: FrameSpec, pose: tuple[float, float, float],
                    height: float, scale: float) -> Any:
    """Draw a fixed frame (not movable, always observed) at ``pose``; returns its shape handle."""
    x, y, yaw = pose
    color = tuple(int(c) for c in spec.color)
    if spec.glyph == "robot_base":
        radius, tall = (v * scale for v in ROBOT_BASE)
        shape = scene.add_cylinder(
            f"/{spec.name}", radius=radius, height=tall, color=color,
            position=(x, y, height + tall / 2),  # viser's cylinder stands along z
        )
        scene.add_label(f"/{spec.name}/label", spec.name, position=(0.0, 0.0, tall / 2 + 0.04 * scale))
        return shape
    node = scene.add_frame(
        f"/{spec.name}", show_axes=False, position=(x, y, height), wxyz=geometry.yaw_to_wxyz(yaw)
    )
    add_frame_glyph(scene, f"/{spec.name}", spec, scale)
    return node


def add_tool(scene: Any, task: Task, scale: float) -> Any:
    """Draw the tool (the reproduced output) at ``/tool``: the broom or a marker sphere with a
    heading tick (along the node's x axis) when the task has a heading. Returns the node handle
    (its position and wxyz are the tool's pose)."""
    node = scene.add_frame("/broom" if task.tool == "broom" else "/tool", show_axes=False)
    if task.tool == "broom":
        scene.add_box("/broom/head", color=(150, 90, 40), dimensions=(0.025, 0.12, 0.02))
        scene.add_box(
            "/broom/handle", color=(120, 80, 40), dimensions=(0.012, 0.012, 0.45),
            position=(-0.11, 0.0, 0.2), wxyz=(math.cos(-0.25), 0.0, math.sin(-0.25), 0.0),
        )
        return node
    scene.add_icosphere(
        "/tool/marker", radius=MARKER_RADIUS * scale, color=(20, 20, 20),
        position=(0.0, 0.0, MARKER_RADIUS * scale),
    )
    if task.heading_dim is not None:
        tick = MARKER_TICK * scale
        scene.add_line_segments(
            "/tool/heading", np.array([[[0.0, 0.0, 0.0], [tick, 0.0, 0.0]]]), colors=(20, 20, 20),
            thickness=LINE_THICKNESS,
        )
    return node
