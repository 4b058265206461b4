"""The 3D scene of one client: the table (or the workspace rectangle), the frames with their
gizmos, the reproduction (trajectory, orientation ticks, flow tube), the tool, and the
demonstrations, Gaussians and taught-take overlays. Everything task-specific is read from the
Session's :class:`~workbench.tasks.task.Task`; nodes are created once and updated in place.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from workbench.server import geometry, glyphs
from workbench.server.gizmo_limits import GizmoTravel
from workbench.server.props import assign
from workbench.tasks.task import Task
from workbench.tube import TUBE_RING, tube_faces

__all__ = ["FADED_OPACITY", "Scene", "camera_for"]

FADED_OPACITY = 0.35  # an unobserved frame keeps its colour, see-through, with a crisp outline
TUBE_COLOR = (120, 120, 140)
TRAJECTORY_COLOR = (30, 30, 30)
SEGMENT_COLOR = (90, 90, 90)
DEMO_COLOR = (170, 170, 170)
TAKE_COLOR = (230, 60, 160)  # a take being recorded or previewed
REFERENCE_COLOR = (70, 130, 240)  # the faint "every frame seen" path
REFERENCE_THICKNESS = 0.004
GATED_COLOR = (220, 0, 0)  # gated steps on the trajectory
GIZMO_SCALE = 0.22  # of the scene scale: a ring large enough to grab
GIZMO_LINE_WIDTH = 3.0
TAKE_GIZMO_SCALE = 1.5 * GIZMO_SCALE  # the tool's gizmo while teaching: the one thing to grab
TABLE_COLOR = (214, 190, 150)
WORKSPACE_COLOR = (236, 232, 222)
WORKSPACE_EDGE = (140, 130, 110)
LOW_EVIDENCE_COLOR = (235, 235, 235)  # a Gaussian fades towards this as its evidence falls
HIDDEN_EVIDENCE = 0.05  # below this share of the points it needs, a Gaussian is not drawn
ORIENTATION_EVERY = 5  # one orientation tick every this many steps
DRAG_TUBE_EVERY = 2
"""While a frame is dragged, the tube has a ring at every this many steps (and the last) ..."""
DRAG_TUBE_RING = 8
"""... of this many vertices: a quarter of the full tube's vertices to build and send at each
redraw of a drag (about 40 KB less per redraw at T = 200); the full tube follows at the drag's end."""
ROBOT_VIEW_OFFSET = (-0.85, 0.0, 1.65)
"""Camera offset from its target for a task with a table (m at the dust table's size): behind the
fixed frames (the robot at the origin), high up."""
PLAN_VIEW_OFFSET = (0.0, -0.5, 1.9)
"""Camera offset for a task without a table: nearly from above, x to the right and y up."""
SPATIAL_VIEW_OFFSET = (-1.0, -1.8, 1.4)
"""Camera offset for a task with 3D frames: from the front left, above, so that heights show."""
CAMERA_FOV = math.radians(40.0)


def camera_for(task: Task) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``(look_at, position)`` of an initial camera that frames the workspace and the fixed frames.

    Parameters
    ----------
    task : the task; its workspace, fixed frames' default poses and surface height are used
    """
    if is_spatial(task):  # the box of the demonstrations and frames (workspace x height range)
        (x0, x1), (y0, y1) = task.workspace
        z0, z1 = task.height_range
        scale = max(x1 - x0, y1 - y0, z1 - z0) / glyphs.REFERENCE_EXTENT
        target = ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
        position = tuple(t + scale * o for t, o in zip(target, SPATIAL_VIEW_OFFSET, strict=True))
        return target, position
    (x0, x1), (y0, y1) = task.workspace
    for name in task.fixed_frames:
        x, y, _ = task.default_poses[name]
        x0, x1, y0, y1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y)
    scale = max(x1 - x0, y1 - y0) / glyphs.REFERENCE_EXTENT
    target = ((x0 + x1) / 2, (y0 + y1) / 2, float(task.surface_height))
    offset = ROBOT_VIEW_OFFSET if task.has_table else PLAN_VIEW_OFFSET
    position = tuple(t + scale * o for t, o in zip(target, offset, strict=True))
    return target, position


def is_spatial(task: Task) -> bool:
    """Whether the task's frames are 3D (poses ``(x, y, z, qw, qx, qy, qz)``, 6-DoF gizmos)."""
    return "z" in task.pose_coordinates


def _skip_self_sync(scene: Any, gizmo: viser.TransformControlsHandle) -> None:
    """Drop viser's echo of a dragged pose for a client-scoped gizmo.

    On every drag update viser queues the new pose for the *other* clients of the gizmo's scope
    (two messages, each waking the event loop). A client-scoped gizmo has no other client, so
    the messages are only built, queued and filtered out again: per drag, on the event loop
    that every tab shares. Server-scoped gizmos (a view on ``ViserServer`` itself) keep it.

    Private viser hooks (7, 8): the scene's ``_owner_id`` (empty for the server's scene) and the
    handle's ``_impl_aux.sync_cb``; upstream, an option to not echo a client-scoped gizmo's
    updates (or viser skipping the echo when a scope has one client) would remove them.
    """
    if getattr(scene, "_owner_id", "") != "":
        gizmo._impl_aux.sync_cb = None


class Scene:
    """The scene nodes of one client (see the module docstring).

    Parameters
    ----------
    scene : the client's ``viser`` scene API
    session : the Session drawn (read once here for the task and the initial state)
    """

    def __init__(self, scene: Any, session: Any) -> None:
        self.api = scene
        task: Task = session.task
        self.task = task
        self.scale = scale = glyphs.scene_scale(task)
        self.height = h = float(task.surface_height)
        self.lift = glyphs.LIFT * scale
        self._build_surface()
        self.fixed = {
            spec.name: glyphs.add_fixed_frame(scene, spec, task.default_poses[spec.name], h, scale)
            for spec in task.frames if not spec.movable
        }
        self.robot = self.fixed.get("robot")
        self.gizmos: dict[str, viser.TransformControlsHandle] = {}
        self.travel: dict[str, GizmoTravel] = {}
        """Each gizmo's travel as the page keeps it: its limits stop it at the workspace edge."""
        self.glyphs: dict[str, glyphs.FrameGlyph] = {}
        self.spatial = is_spatial(task)
        for name in task.movable_frames:
            self.travel[name] = GizmoTravel()
            self.gizmos[name] = self._add_gizmo(name, session.poses[name])
            _skip_self_sync(scene, self.gizmos[name])
            self.glyphs[name] = glyphs.add_frame_glyph(
                scene, f"/frames/{name}", task.frame(name), scale, under_gizmo=True
            )
        self.shapes = {n: g.shape for n, g in self.glyphs.items()}
        self.outlines = {n: g.outline for n, g in self.glyphs.items()}
        self.axes = {n: g.axis for n, g in self.glyphs.items()}
        self.labels = {n: g.label for n, g in self.glyphs.items()}
        self._build_reproduction(session)
        self.tool = glyphs.add_tool(scene, task, scale)
        self.demos = scene.add_line_segments(
            "/overlays/demonstrations", self.demo_segments(session.demoset), colors=DEMO_COLOR,
            thickness=0.002, visible=False,
        )
        self.gaussians = {
            name: scene.add_line_segments(
                f"/overlays/gaussians/{name}", np.zeros((session.model.n_components * 32, 2, 3)),
                colors=task.colors[name], thickness=0.002, visible=False,
            )
            for name in task.frame_names
        }
        self.take_line = scene.add_line_segments(
            "/teach/take", np.zeros((1, 2, 3)), colors=TAKE_COLOR, thickness=0.006, visible=False
        )
        self.take_gizmo: viser.TransformControlsHandle | None = None
        self._live_take: list[Any] = []
        """The pieces of a take's path drawn while it is recorded (:meth:`append_take`)."""
        self._path: tuple[Any, np.ndarray] | None = None
        """The tool's gizmo while teaching (:meth:`add_take_gizmo`, created on the first take)."""

    def _build_reproduction(self, session: Any) -> None:
        """The reproduction's nodes: trajectory, orientation ticks, the faint "every frame seen"
        path, the gated steps and the flow tube."""
        scene, task = self.api, self.task
        T = task.n_steps if len(session.t) == 0 else len(session.t)
        self.trajectory = scene.add_line_segments(
            "/reproduction/trajectory", np.zeros((T - 1, 2, 3)), colors=TRAJECTORY_COLOR,
            thickness=0.004,
        )
        self.segments = scene.add_line_segments(
            "/reproduction/orientation", np.zeros((len(range(0, T, ORIENTATION_EVERY)), 2, 3)),
            colors=SEGMENT_COLOR, thickness=0.003, visible=task.heading_dim is not None,
        )
        self.reference = scene.add_line_segments(
            "/reproduction/reference", np.zeros((T - 1, 2, 3)), colors=REFERENCE_COLOR,
            thickness=REFERENCE_THICKNESS, visible=False,
        )
        self.gated = scene.add_line_segments(
            "/reproduction/gated", np.zeros((1, 2, 3)), colors=GATED_COLOR, thickness=0.008,
            visible=False,
        )
        tube = session.tube
        self._tube_buffer: np.ndarray | None = None
        """The tube's vertices as last computed (:meth:`draw_tube` writes the next ones into it)."""
        self.tube = scene.add_mesh_simple(
            "/reproduction/tube", tube.vertices, tube.faces, color=TUBE_COLOR, opacity=0.25,
            side="double", cast_shadow=False, receive_shadow=False,
        )

    def _add_gizmo(self, name: str, pose: tuple[float, ...]) -> viser.TransformControlsHandle:
        """Frame ``name``'s transform control: in the plane with a ring about the vertical
        (planar), or 6-DoF with rings about all three axes (3D frames; the Session bounds the
        position, the page does not)."""
        common = dict(scale=GIZMO_SCALE * self.scale, line_width=GIZMO_LINE_WIDTH, disable_sliders=False,
                      depth_test=False)
        if self.spatial:
            return self.api.add_transform_controls(
                f"/frames/{name}", active_axes=(True, True, True), disable_rotations=False,
                position=tuple(pose[:3]), wxyz=tuple(pose[3:7]), **common,
            )
        x, y, yaw = pose
        return self.api.add_transform_controls(
            f"/frames/{name}", active_axes=(True, True, False),
            translation_limits=self.travel[name].limits((x, y, yaw), self.task.workspace),
            position=(x, y, self.height + self.lift), wxyz=geometry.yaw_to_wxyz(yaw), **common,
        )

    def add_take_gizmo(self) -> viser.TransformControlsHandle:
        """The tool's gizmo for teaching: translation in the plane (and height for 3-D positions),
        rotation about the vertical where the task has a heading. Created once, then reused."""
        if self.take_gizmo is None:
            task = self.task
            self.take_gizmo = self.api.add_transform_controls(
                "/teach/tool", scale=TAKE_GIZMO_SCALE * self.scale, line_width=GIZMO_LINE_WIDTH + 1,
                active_axes=(True, True, len(task.position_dims) == 3),
                disable_rotations=task.heading_dim is None, depth_test=False, visible=False,
            )
        return self.take_gizmo

    def _build_surface(self) -> None:
        (x0, x1), (y0, y1) = self.task.workspace
        h = self.height
        centre = ((x0 + x1) / 2, (y0 + y1) / 2)
        if self.task.has_table:
            self.table = self.api.add_box(
                "/table", color=TABLE_COLOR, dimensions=(x1 - x0, y1 - y0, 0.02),
                position=(centre[0], centre[1], h - 0.01), cast_shadow=False,
            )
            return
        corners = geometry.rectangle_points(x0, x1, y0, y1, z=h)
        self.table = self.api.add_mesh_simple(
            "/workspace", corners, np.array([[0, 1, 2], [0, 2, 3]]), color=WORKSPACE_COLOR,
            side="double", cast_shadow=False, receive_shadow=False,
        )
        self.api.add_line_segments(
            "/workspace/edge", geometry.closed_outline_segments(corners + [0, 0, self.lift]),
            colors=WORKSPACE_EDGE, thickness=0.003,
        )

    # -- drawing ------------------------------------------------------------------------------
    def positions(self, outputs: np.ndarray) -> np.ndarray:
        """Scene points ``(..., 3)`` of outputs ``(..., D)``, lifted off a 2-D surface."""
        xyz = self.task.position(outputs)
        if len(self.task.position_dims) == 2:
            xyz[..., 2] += 2 * self.lift
        return xyz

    def demo_segments(self, demoset: Any) -> np.ndarray:
        """Segments ``(N, 2, 3)`` of every demonstration's path."""
        return np.concatenate(
            [geometry.polyline_segments(self.positions(d.data[:, 1:])) for d in demoset.demos]
        )

    def draw_frame_pose(self, name: str, pose: tuple[float, ...]) -> None:
        gizmo = self.gizmos[name]
        if self.spatial:  # (x, y, z, qw, qx, qy, qz): the gizmo's own pose
            gizmo.position = tuple(float(v) for v in pose[:3])
            gizmo.wxyz = tuple(float(v) for v in pose[3:7])
            return
        x, y, yaw = pose
        gizmo.position = (x, y, self.height + self.lift)
        gizmo.wxyz = geometry.yaw_to_wxyz(yaw)
        gizmo.translation_limits = self.travel[name].limits(pose, self.task.workspace)

    def draw_fading(self, name: str, seen: bool) -> None:
        """Fade frame ``name`` while it is not observed: see-through, outlined, labelled so."""
        glyph = self.glyphs[name]
        glyph.shape.color = glyph.color
        glyph.shape.opacity = None if seen else FADED_OPACITY
        if glyph.outline is not None:
            glyph.outline.visible = not seen
        if glyph.axis is not None:
            glyph.axis.colors = glyph.axis_colors(seen)
        glyph.label.text = name if seen else f"{name} (not observed)"

    def orientation_segments(self, mean: np.ndarray) -> np.ndarray:
        heading = self.task.heading(mean)
        xyz_heading = np.concatenate([self.positions(mean), heading[:, None]], axis=1)
        return geometry.orientation_segments(
            xyz_heading, every=ORIENTATION_EVERY, half_length=0.03 * self.scale
        )

    def draw_outputs(self, session: Any, show_segments: bool) -> None:
        """Trajectory and orientation ticks of the current reproduction."""
        rep = session.reproduction
        self.trajectory.points = self.path_segments(rep)
        show_segments = show_segments and self.task.heading_dim is not None
        assign(self.segments, visible=show_segments)
        if show_segments:
            self.segments.points = self.orientation_segments(rep.mean)

    def draw_tube(self, session: Any, show_tube: bool, dragging: bool = False) -> None:
        """The flow tube of the current reproduction; while ``dragging``, the coarser one
        (:data:`DRAG_TUBE_EVERY`, :data:`DRAG_TUBE_RING`)."""
        assign(self.tube, visible=show_tube)
        if show_tube:  # the vertices into the scene's buffer; the faces only when their count changes
            every, ring = (DRAG_TUBE_EVERY, DRAG_TUBE_RING) if dragging else (1, TUBE_RING)
            self._tube_buffer = vertices = session.tube_vertices(every, ring, out=self._tube_buffer)
            if self.tube.faces.shape[0] != tube_faces(len(vertices) // ring, ring).shape[0]:
                self.tube.faces = tube_faces(len(vertices) // ring, ring)
            self.tube.vertices = vertices

    def path_segments(self, rep: Any) -> np.ndarray:
        """Segments ``(T - 1, 2, 3)`` of reproduction ``rep``'s path (float32, as viser sends
        them), computed once per reproduction: the trajectory and its gated steps share them."""
        if self._path is None or self._path[0] is not rep:
            segments = geometry.polyline_segments(self.positions(rep.mean)).astype(np.float32)
            self._path = (rep, segments)
        return self._path[1]

    def draw_comparison(self, session: Any, show_reference: bool) -> None:
        """The faint "every frame seen" path (when a frame is hidden or windowed and
        ``show_reference``) and the gated steps in red on the trajectory."""
        hidden = not session.availability().all()
        show_reference = show_reference and hidden
        assign(self.reference, visible=show_reference)
        if show_reference:
            mean = session.reference_reproduction.mean
            self.reference.points = geometry.polyline_segments(self.positions(mean))
        gate = session.confidence_gate
        steps = np.flatnonzero(gate[:-1] | gate[1:])  # a segment touching a gated step
        assign(self.gated, visible=len(steps) > 0)
        if len(steps):
            segments = self.path_segments(session.reproduction)
            lifted = segments[steps] + np.array([0.0, 0.0, self.lift])  # above the black line
            self.gated.points = lifted

    def draw_gaussians(self, session: Any, show: bool) -> dict[str, float]:
        """The frames' 1-sigma ellipses (xy); returns each frame's widest semi-axis."""
        for handle in self.gaussians.values():
            assign(handle, visible=show)
        if not show:
            return {}
        ix, iy = self.task.position_dims[:2]
        widest = {}
        for name, g in session.frame_gaussians.items():
            xy = g.covariances[:, [ix, iy]][:, :, [ix, iy]]
            shown = g.evidence >= HIDDEN_EVIDENCE
            # a Gaussian that saw (almost) no point of this frame is the broad low-evidence
            # widening: it says nothing, so it is collapsed to its centre, not drawn huge
            xy = np.where(shown[:, None, None], xy, 0.0)
            segments = geometry.ellipse_outline(self.positions(g.means), xy)
            n_points = len(segments) // len(xy)
            colour = np.asarray(self.task.colors[name], dtype=float)
            fade = np.repeat(1.0 - g.evidence, n_points)[:, None, None]  # faded with low evidence
            colours = colour + (np.asarray(LOW_EVIDENCE_COLOR, dtype=float) - colour) * fade
            handle = self.gaussians[name]
            handle.points = segments
            handle.colors = np.broadcast_to(colours, segments.shape).astype(np.uint8)
            widest[name] = float(geometry.sigma_semi_axes(xy[shown])[:, 1].max()) if shown.any() else 0.0
        return widest

    def draw_tool(self, outputs: np.ndarray) -> None:
        """Put the tool at outputs ``(D,)`` (its heading turns it, when the task has one)."""
        self.tool.position = tuple(float(v) for v in self.task.position(outputs))
        heading = self.task.heading(outputs)
        self.tool.wxyz = geometry.yaw_to_wxyz(0.0 if heading is None else float(heading))

    def append_take(self, outputs: np.ndarray) -> None:
        """Draw one more piece of the path of a take being recorded, ``(n, D)`` with ``n >= 2``
        (its first point the last of the previous piece): each message carries only the new
        piece, however long the take grows."""
        if len(outputs) < 2:
            return
        self._live_take.append(self.api.add_line_segments(
            f"/teach/live/{len(self._live_take)}", geometry.polyline_segments(self.positions(outputs)),
            colors=TAKE_COLOR, thickness=0.006,
        ))

    def clear_live_take(self) -> None:
        """Remove the pieces drawn by :meth:`append_take`."""
        for piece in self._live_take:
            piece.remove()
        self._live_take.clear()

    def draw_take(self, outputs: np.ndarray | None) -> None:
        """Show the path of a take ``(N, D)`` (None hides it)."""
        if outputs is None or len(outputs) < 2:
            self.take_line.visible = False
            return
        self.take_line.points = geometry.polyline_segments(self.positions(outputs))
        self.take_line.visible = True
