"""Frames panel: per movable frame, "observed", its observation window and its x, y, yaw."""

from __future__ import annotations

import math
from typing import Any

from workbench.server.panels import Drawn


class FramesPanel:
    """One folder per movable frame of the task (the first one open)."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        task = s.task
        self.view = view
        self._drawn = Drawn()
        self.observed_boxes: dict[str, Any] = {}
        self.window_sliders: dict[str, Any] = {}
        self.pose_fields: dict[str, tuple[Any, Any, Any]] = {}
        (x0, x1), (y0, y1) = task.workspace
        t0, t1 = s.time_range
        ix, iy = task.position_dims[:2]
        x_label, y_label = (_label(task.output_names[i], task.output_units[i]) for i in (ix, iy))
        step = float(f"{max(x1 - x0, y1 - y0) / 200:.1g}")  # 0.005 m on the dust table
        time_step = float(f"{(t1 - t0) / 200:.2g}")
        movable = s.movable_frames
        # Open the first target frame (a dust area), else the first movable frame.
        areas = [n for n in movable if task.frame(n).glyph == "dust_area"]
        first_open = (areas or list(movable))[0]
        with gui.add_folder("Frames"):
            for name in movable:
                with gui.add_folder(name, expand_by_default=name == first_open):
                    box = gui.add_checkbox("observed", initial_value=s.observed[name])
                    box.on_update(view.guarded(lambda _e, n=name: self._on_observed(n)))
                    window = gui.add_multi_slider(
                        "window [s]", min=t0, max=t1, step=time_step,
                        initial_value=s.windows[name], min_range=time_step,
                    )
                    window.on_update(view.guarded(lambda _e, n=name: self._on_window(n)))
                    x, y, yaw = s.poses[name]
                    fx = gui.add_number(x_label, x, min=x0, max=x1, step=step)
                    fy = gui.add_number(y_label, y, min=y0, max=y1, step=step)
                    fyaw = gui.add_number("yaw [deg]", math.degrees(yaw), min=-180.0,
                                          max=180.0, step=1.0)
                    for field, axis in ((fx, "x"), (fy, "y"), (fyaw, "yaw")):
                        field.on_update(
                            view.guarded(lambda _e, n=name, a=axis: self._on_pose_field(n, a))
                        )
                self.observed_boxes[name] = box
                self.window_sliders[name] = window
                self.pose_fields[name] = (fx, fy, fyaw)

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        poses, observed, windows = s.poses, s.observed, s.windows
        for name in s.movable_frames:
            if not self._drawn.changed(name, (poses[name], observed[name], windows[name]), force):
                continue
            x, y, yaw = poses[name]
            fx, fy, fyaw = self.pose_fields[name]
            view.sync(fx, round(x, 4))
            view.sync(fy, round(y, 4))
            view.sync(fyaw, round(math.degrees(yaw), 3))
            view.sync(self.observed_boxes[name], observed[name])
            view.sync(self.window_sliders[name], tuple(windows[name]))

    def _on_observed(self, name: str) -> None:
        self.view.session.set_observed(name, bool(self.observed_boxes[name].value))
        self.view.request_render()

    def _on_window(self, name: str) -> None:
        t0, t1 = self.window_sliders[name].value
        self.view.session.set_observation_window(name, float(t0), float(t1))
        self.view.request_render()

    def _on_pose_field(self, name: str, axis: str) -> None:
        """Move along the edited coordinate only (the others keep their exact values)."""
        fx, fy, fyaw = self.pose_fields[name]
        s = self.view.session
        if axis == "x":
            s.move_frame(name, x=float(fx.value))
        elif axis == "y":
            s.move_frame(name, y=float(fy.value))
        else:
            s.move_frame(name, yaw=math.radians(float(fyaw.value)))
        self.view.request_render()


def _label(name: str, unit: str) -> str:
    """A field label: ``"x [m]"``, or just ``"x1"`` without a unit."""
    return f"{name} [{unit}]" if unit else name
