"""Frames panel: per movable frame, "observed", when it is seen (a readout, the window slider and
its t0 / t1 fields) and its pose fields: x, y, yaw, or x, y, z, roll, pitch, yaw for a task with 3D
frames (typed fields: applied on Enter)."""

from __future__ import annotations

import math
from typing import Any

from workbench.server.memory_view import Ghosts
from workbench.server.panels import Drawn, PanelSpec
from workbench.server.panels.fields import TypedField
from workbench.server.props import assign
from workbench.session.limits import input_limits

POSE_DIGITS = 3
"""Decimals of a pose field, positions (mm in metres) and angles (degrees) alike."""
FIRST_USE_HINT = (
    "*Drag a frame's gizmo in the scene to move it; untick **observed** to hide it (the paper's "
    "missing frame) and watch the path, its tube and the plots change.*"
)
OBSERVED_HINT = (
    "Untick to hide the frame from the model (the paper's missing task parameter): its "
    "importance drops to 0 and the other frames take over."
)
REMEMBER_HINT = (
    "Tick to hold the frame where it was last seen while it is not seen, with an uncertainty that "
    "grows with the time since (drawn as a faded ghost with its circle); off is the paper, which "
    "drops it. An unticked remembered frame counts as seen at the start."
)
WINDOW_HINT = (
    "The frame is observed only between t0 and t1 (the paper's availability V_n, a closed "
    "interval); outside it the model reproduces without it."
)


def seen_text(observed: bool, window: tuple[float, float], time_range: tuple[float, float]) -> str:
    """When a frame is seen, in words: ``"observed 3.0-6.0 s"``, ``"observed throughout
    (0.0-10.0 s)"`` or ``"hidden: not observed at any time"``."""
    if not observed:
        return "hidden: not observed at any time"
    t0, t1 = window
    if (t0, t1) == tuple(time_range):
        return f"observed throughout ({t0:.1f}-{t1:.1f} s)"
    return f"observed {t0:.1f}-{t1:.1f} s"


class FramesPanel:
    """One folder per movable frame of the task (the first one open)."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        task = s.task
        self.view = view
        self._drawn = Drawn()
        self.observed_boxes: dict[str, Any] = {}
        self.remember_boxes: dict[str, Any] = {}
        self.seen_labels: dict[str, Any] = {}
        self.window_sliders: dict[str, Any] = {}
        self.window_fields: dict[str, tuple[TypedField, TypedField]] = {}
        self.pose_fields: dict[str, tuple[TypedField, ...]] = {}
        """Per frame, a field per coordinate of ``task.pose_coordinates``: x, y, yaw (planar) or
        x, y, z, roll, pitch, yaw (3D frames)."""
        limits = input_limits(s)
        t0, t1 = s.time_range
        time_step = float(f"{(t1 - t0) / 200:.2g}")
        movable = s.movable_frames
        first_open = task.focus_frame or movable[0]  # the frame the task shows first
        refuse = view.refuse
        with gui.add_folder("Frames"):
            self.first_use = gui.add_markdown(FIRST_USE_HINT)
            for name in movable:
                with gui.add_folder(name, expand_by_default=name == first_open):
                    box = gui.add_checkbox("observed", initial_value=s.observed[name],
                                           hint=OBSERVED_HINT)
                    box.on_update(view.guarded(lambda _e, n=name: self._on_observed(n)))
                    remember = gui.add_checkbox("remember", initial_value=s.remembered[name],
                                                hint=REMEMBER_HINT)
                    remember.on_update(view.guarded(lambda _e, n=name: self._on_remember(n)))
                    self.remember_boxes[name] = remember
                    self.seen_labels[name] = gui.add_markdown(
                        seen_text(s.observed[name], s.windows[name], s.time_range)
                    )
                    window = gui.add_multi_slider(
                        "window [s]", min=t0, max=t1, step=time_step,
                        initial_value=s.windows[name], min_range=time_step, hint=WINDOW_HINT,
                    )
                    window.on_update(view.guarded(lambda _e, n=name: self._on_window(n)))
                    w0, w1 = s.windows[name]
                    f0 = TypedField(
                        gui, "seen from [s]", w0, limits[f"{name}.t0"],
                        lambda v, n=name: self._set_window(n, t0=v), refuse, digits=2,
                        hint="Start of the observation window.",
                    )
                    f1 = TypedField(
                        gui, "seen until [s]", w1, limits[f"{name}.t1"],
                        lambda v, n=name: self._set_window(n, t1=v), refuse, digits=2,
                        hint="End of the observation window.",
                    )
                    self.pose_fields[name] = self._pose_fields(gui, name, limits, refuse)
                self.observed_boxes[name] = box
                self.window_sliders[name] = window
                self.window_fields[name] = (f0, f1)
        self.ghosts = Ghosts(view)
        """The remembered frames' ghosts and the paper's dropped path (drawn with this panel)."""

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        poses, observed, windows, remembered = s.poses, s.observed, s.windows, s.remembered
        for name in s.movable_frames:
            key = (poses[name], observed[name], windows[name], remembered[name])
            if not self._drawn.changed(name, key, force):
                continue
            view.sync(self.remember_boxes[name], remembered[name])
            for field, value in zip(self.pose_fields[name], pose_values(s.task, poses[name]), strict=True):
                field.show(value)
            view.sync(self.observed_boxes[name], observed[name])
            view.sync(self.window_sliders[name], tuple(windows[name]))
            for field, value in zip(self.window_fields[name], windows[name], strict=True):
                field.show(value)
            assign(self.seen_labels[name], content=seen_text(observed[name], windows[name], s.time_range))
        self.ghosts.draw(view, force)

    def _pose_fields(self, gui: Any, name: str, limits: dict, refuse: Any) -> tuple[TypedField, ...]:
        """The pose fields of frame ``name``, in the order of ``task.pose_coordinates``."""
        task = self.view.session.task
        values = pose_values(task, self.view.session.poses[name])
        fields = []
        for coordinate, value in zip(task.pose_coordinates, values, strict=True):
            if coordinate in ANGLES:
                hint = ANGLES["3d yaw" if coordinate == "yaw" and len(values) == 6 else coordinate]
                fields.append(TypedField(
                    gui, f"{coordinate} [deg]", value, limits[coordinate],
                    lambda v, n=name, c=coordinate: self._move(n, **{c: math.radians(v)}), refuse,
                    digits=POSE_DIGITS, hint=hint,
                ))
                continue
            i = task.position_dims["xyz".index(coordinate)]
            label = _label(task.output_names[i], task.output_units[i])
            fields.append(TypedField(
                gui, label, value, limits[f"{name}.{coordinate}"],
                lambda v, n=name, c=coordinate: self._move(n, **{c: v}), refuse,
                digits=POSE_DIGITS, hint="Position of the frame.",
            ))
        return tuple(fields)

    def _on_observed(self, name: str) -> None:
        self.view.session.set_observed(name, bool(self.observed_boxes[name].value))
        self.view.request_render()

    def _on_remember(self, name: str) -> None:
        self.view.session.set_remember(name, bool(self.remember_boxes[name].value))
        self.view.request_render()

    def _on_window(self, name: str) -> None:
        t0, t1 = self.window_sliders[name].value
        self.view.session.set_observation_window(name, float(t0), float(t1))
        self.view.request_render()

    def _set_window(self, name: str, t0: float | None = None, t1: float | None = None) -> None:
        old0, old1 = self.view.session.windows[name]
        self.view.session.set_observation_window(
            name, old0 if t0 is None else t0, old1 if t1 is None else t1
        )
        self.view.request_render()

    def _move(self, name: str, **pose: float) -> None:
        """Move along the edited coordinate only (the others keep their exact values)."""
        self.view.session.move_frame(name, **pose)
        self.view.request_render()


ANGLES = {
    "roll": "Turn about the world x axis (extrinsic x-y-z: roll, then pitch, then yaw).",
    "pitch": "Turn about the world y axis (extrinsic x-y-z: roll, then pitch, then yaw).",
    "yaw": "Heading of the frame; wrapped to -180..180.",
    "3d yaw": "Turn about the world z axis (extrinsic x-y-z: roll, then pitch, then yaw).",
}
"""The angle fields and their hints."""


def pose_values(task: Any, pose: tuple[float, ...]) -> tuple[float, ...]:
    """The field values of ``pose`` in the order of ``task.pose_coordinates``, angles in degrees:
    ``(x, y, yaw)`` or ``(x, y, z, roll, pitch, yaw)`` (``task.rpy`` of the quaternion)."""
    if len(task.pose_coordinates) == 3:
        x, y, yaw = pose
        return (x, y, math.degrees(yaw))
    return (*pose[:3], *(math.degrees(a) for a in task.rpy(pose)))


def _label(name: str, unit: str) -> str:
    """A field label: ``"x [m]"``, or just ``"x1"`` without a unit."""
    return f"{name} [{unit}]" if unit else name


PANEL = PanelSpec("frames", 20, FramesPanel)
