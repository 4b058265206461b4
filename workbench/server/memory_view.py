"""Remembered frames in the view (issue 23): the ghost of a frame held where it was last seen, its
uncertainty, the paper's dropped path beside the remembered one, and the "fill gaps before
training" switch of the Model panel.

* **Ghost**: while a remembered frame is not seen at the playback time
  (:meth:`~workbench.session.memory.MemoryMixin.remembered_pose`), a faded copy of its glyph
  (:data:`GHOST_OPACITY`, labelled "(remembered)") stands at the remembered pose, with the
  1-sigma circle of its position uncertainty around the origin. The uncertainty is isotropic
  (``var * I``), so the circle is its 1-sigma section in the frame's plane (planar tasks: the
  table; 3D tasks: the frame's own xy plane, turned with it); its radius ``sqrt(var)`` grows
  with the time since the frame was seen, as the time slider moves on.
* During a robot run the ghosts are the run's (:meth:`~workbench.session.robot.LiveRun.remembered`):
  where each frame was last seen *in the run*, e.g. before it was moved while occluded.
* **The paper's drop**: a grey dashed path, the reproduction with the remembered frames dropped
  where they are not seen (:attr:`~workbench.session.memory.MemoryMixin.dropped_reproduction`),
  shown with the comparison paths (Overlays, "every-frame-seen path") while a frame is remembered.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.server import geometry, glyphs
from workbench.server.props import assign

__all__ = ["DROPPED_COLOR", "FILL_GAPS_HINT", "GHOST_OPACITY", "Ghosts", "add_fill_gaps_switch", "ghost_ring"]

GHOST_OPACITY = 0.15
RING_POINTS = 48
RING_THICKNESS = 0.003
DROPPED_COLOR = (140, 140, 140)
DROPPED_THICKNESS = 0.003
FILL_GAPS_HINT = (
    "Off (the paper): a frame's unseen steps in a demonstration are left out of training. On: they "
    "get the frame's pose held from both sides, with an uncertainty, and count as well as it is known."
)


def ghost_ring(radius: float, height: float) -> np.ndarray:
    """The 1-sigma circle ``(RING_POINTS, 2, 3)`` of radius ``radius`` about the origin, at ``height``."""
    return geometry.ellipse_outline(
        np.array([[0.0, 0.0, height]]), np.eye(2)[None] * radius**2, n_points=RING_POINTS
    )


def dashed(segments: np.ndarray) -> np.ndarray:
    """Every other segment of a polyline's ``(N, 2, 3)``: a dashed line."""
    return segments[::2]


class Ghosts:
    """The ghosts of the movable frames and the dropped path of one client (the Frames panel
    draws them)."""

    def __init__(self, view: Any) -> None:
        scene, task = view.client.scene, view.session.task
        self.spatial = "z" in task.pose_coordinates
        self.height = float(task.surface_height)
        self.scale = scale = glyphs.scene_scale(task)
        self.lift = glyphs.LIFT * scale
        self.nodes: dict[str, Any] = {}
        self.glyphs: dict[str, glyphs.FrameGlyph] = {}
        self.rings: dict[str, Any] = {}
        self.radii: dict[str, float] = {}
        """The radius each ghost's circle was drawn with (0 when hidden): for tests and readouts."""
        for name in task.movable_frames:
            node = scene.add_frame(f"/ghosts/{name}", show_axes=False, visible=False)
            glyph = glyphs.add_frame_glyph(scene, f"/ghosts/{name}", task.frame(name), scale)
            glyph.shape.opacity = GHOST_OPACITY
            glyph.label.text = f"{name} (remembered)"
            self.rings[name] = scene.add_line_segments(
                f"/ghosts/{name}/uncertainty", ghost_ring(0.0, 2 * self.lift), colors=glyph.color,
                thickness=RING_THICKNESS,
            )
            self.nodes[name], self.glyphs[name], self.radii[name] = node, glyph, 0.0
        T = max(len(view.session.t), 2)
        self.dropped = scene.add_line_segments(
            "/reproduction/dropped", np.zeros((len(range(0, T - 1, 2)), 2, 3)), colors=DROPPED_COLOR,
            thickness=DROPPED_THICKNESS, visible=False,
        )
        self._key: Any = None

    def draw(self, view: Any, force: bool) -> None:
        """Place the ghosts at the playback time and draw the dropped path (when either changed)."""
        s = view.session
        v = s.versions
        show_path = bool(view.overlays.show_reference.value)
        run = getattr(view.robot, "run", None)
        live = run is not None and not run.finished  # during a robot run: its own, online memory
        key = (v.dataset, v.model, v.frames, v.time, show_path, id(run) if live else None,
               run.stepper.steps if live else None)
        if not force and key == self._key:
            return
        self._key = key
        held = run.remembered() if live else None
        holding = bool(s.memory.held.any())  # no frame held anywhere: no ghost to look up
        for name in s.movable_frames:
            ghost = held.get(name) if live else s.remembered_pose(name) if holding else None
            self._draw_ghost(name, ghost)
        remembering = holding and show_path
        assign(self.dropped, visible=remembering)
        if remembering:
            mean = s.dropped_reproduction.mean
            self.dropped.points = dashed(geometry.polyline_segments(view.scene.positions(mean)))

    def _draw_ghost(self, name: str, ghost: Any) -> None:
        node = self.nodes[name]
        assign(node, visible=ghost is not None)
        if ghost is None:
            self.radii[name] = 0.0
            return
        if self.spatial:
            node.position = tuple(float(c) for c in ghost.pose[:3])
            node.wxyz = tuple(float(c) for c in ghost.pose[3:7])
        else:
            x, y, yaw = ghost.pose
            node.position = (float(x), float(y), self.height + self.lift)
            node.wxyz = geometry.yaw_to_wxyz(float(yaw))
        if ghost.radius != self.radii[name]:
            self.rings[name].points = ghost_ring(ghost.radius, 2 * self.lift)
            self.radii[name] = ghost.radius


def add_fill_gaps_switch(gui: Any, view: Any, panel: Any) -> Any:
    """The "fill gaps before training" checkbox (off by default); ticking it refits in the
    background with the Model panel's progress (``panel.showing_progress``)."""
    box = gui.add_checkbox(
        "fill gaps before training", initial_value=view.session.fill_gaps_before_training,
        hint=FILL_GAPS_HINT,
    )

    def on_update(_event: Any) -> None:
        flag = bool(box.value)

        def job() -> str:
            with panel.showing_progress() as progress:
                view.session.set_fill_gaps(flag, progress=progress)
            return "Refitted " + ("on the demonstrations with their gaps filled." if flag
                                  else "on the demonstrations as recorded (the paper).")

        view.run_background("Refitting...", job)

    box.on_update(view.guarded(on_update))
    return box
