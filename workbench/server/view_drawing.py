"""The scene part of a view's render: gizmos, fading, trajectory, tube (a mixin of
:class:`~workbench.server.view.ClientView`, which holds the state these read)."""

from __future__ import annotations

from typing import Any

from workbench.server.props import assign


class SceneDrawing:
    """Draws the Session's frames and outputs into ``self.scene``; expects the attributes of
    :class:`~workbench.server.view.ClientView` (``session``, ``scene``, ``overlays``,
    ``_drawn``, ``_dragging``, ``_tube_rate``)."""

    session: Any
    scene: Any
    overlays: Any
    _drawn: dict
    _dragging: set
    _tube_rate: Any

    def _draw_gizmos(self, force: bool) -> None:
        """Gizmos of the frames whose pose changed (all of them if ``force``); a gizmo being
        dragged is left alone (never fight the user's hand: it is synced at drag end)."""
        drawn = self._drawn.setdefault("gizmos", {})
        poses = self.session.poses
        for name in self.session.movable_frames:
            dragging = name in self._dragging
            key = (poses[name], dragging)
            if not force and drawn.get(name) == key:
                continue
            drawn[name] = key
            if not dragging:
                self.scene.draw_frame_pose(name, poses[name])

    def _draw_fading(self, force: bool) -> None:
        """Fade each frame that is not observed at the current time."""
        s = self.session
        drawn = self._drawn.setdefault("seen", {})
        for name in s.movable_frames:
            seen = s.is_observed_at(name)
            if not force and drawn.get(name) == seen:
                continue
            drawn[name] = seen
            self.scene.draw_fading(name, seen)

    def _draw_tube(self, show: bool, force: bool) -> None:
        """The flow tube, coarse until the drag ends, at most every ``drag_rate.DRAG_PERIOD``
        while dragging (the newest one follows; the drag's end draws the full tube at once)."""
        s, dragging = self.session, bool(self._dragging)
        key = ((s.versions.dataset, s.versions.model, s.versions.frames), dragging, show)
        if self._drawn.get("tube") == key or self._tube_rate.wait(self, force):
            return
        self.scene.draw_tube(s, show, dragging)
        self._tube_rate.drawn()
        self._drawn["tube"] = key

    def _draw_outputs(self, overlays: tuple[bool, bool, bool, bool]) -> None:
        _show_tube, show_segments, show_demos, show_gaussians = overlays
        self.scene.draw_outputs(self.session, show_segments)
        assign(self.scene.demos, visible=show_demos)
        widest = self.scene.draw_gaussians(self.session, show_gaussians)
        task = self.session.task
        unit = task.output_units[task.position_dims[0]]
        self.overlays.show_widest(widest if show_gaussians else None, unit)
