"""Plots panel: frame importance, log10 precision and the LQR's stiffness ``log10 |Kp|`` over the
reproduction (the robot softens where a frame is not seen), with axis labels,
the current time marked, the gated steps and the steps where each frame is not seen shaded
(data built by :mod:`workbench.server.plots`). Hovering a plot shows the values at the cursor in
its legend. viser 1.1.1 sends no click on a plot to the server, so the time is set with the
slider or the time field of the Playback panel, not by clicking a plot."""

from __future__ import annotations

import time as _time
from typing import Any

import numpy as np
import viser

from workbench.server import plots
from workbench.server.drag_rate import (
    DRAG_PATIENCE,
    DRAG_PERIOD,
    DRAG_STIFFNESS_PATIENCE,
    DRAG_STIFFNESS_PERIOD,
    DragRate,
)
from workbench.server.panels import Drawn, PanelSpec

PLOT_PADDING = (12, 24, 0, 0)  # top, right, bottom, left (px): room for the top tick label
PLOT_LEGEND = {"live": True}  # the legend shows the values under the cursor (hover)
DRAG_PLOT_PERIOD = DRAG_PERIOD
"""While a frame is dragged, the importance and precision plots are redrawn at most once in this
many seconds (10 Hz, what the eye follows; the drag itself is answered at every update), the
stiffness plot every ``DRAG_STIFFNESS_PERIOD``; the newest data follows within the period, and the
drag's end always draws the final state (:mod:`workbench.server.drag_rate`)."""
DRAG_PLOT_PATIENCE = DRAG_PATIENCE
"""While other tabs wait for the server (many tabs dragging at once), a dragged frame's plots wait
for a free moment, up to this many seconds after their last redraw: the drags are answered first."""


def unseen_steps(session: Any) -> dict:
    """``{name: (T,) bool}`` for each movable frame: the steps where it is not observed."""
    available = session.availability()
    names = session.frame_names
    return {n: ~available[:, names.index(n)] for n in session.movable_frames}


def stiffness_along(session: Any, unseen: dict) -> tuple:
    """``(t, log10 |Kp_t|, unseen)`` over the reproduction's steps but its last two (the LQR's
    gains fall to zero at the horizon's end: ``K_{T-2} = 0``)."""
    stiffness = session.lqr_stiffness()
    n = max(len(stiffness) - 1, 1)
    log10_kp = np.linalg.slogdet(stiffness[:n])[1] / np.log(10.0)
    t = session.reproduction.t[:n]
    return t, log10_kp, {name: flags[:n] for name, flags in unseen.items()}


class PlotsPanel:
    """The importance plot (one line per frame, in the task's colours) and the precision plot."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        self._drawn = Drawn()
        self._rate = DragRate()  # the importance and precision plots while dragging
        self._stiffness_rate = DragRate(DRAG_STIFFNESS_PERIOD, DRAG_STIFFNESS_PATIENCE,
                                        key="render-later-stiffness")
        rep = s.reproduction
        unseen = unseen_steps(s)
        with gui.add_folder("Plots"):
            data, series, scales = plots.importance_plot(
                rep.t, rep.importance, s.frame_names, s.task.colors, s.time, unseen
            )
            self.importance_plot = gui.add_uplot(
                data, series, scales=scales, axes=plots.IMPORTANCE_AXES,
                title="Frame importance (shaded: frame not seen)", aspect=1.4,
                padding=PLOT_PADDING, legend=PLOT_LEGEND,
            )
            data, series, scales = plots.precision_plot(
                rep.t, s.log10_precision, s.confidence_gate, s.confidence_threshold, s.time,
                unseen, s.task.colors,
            )
            self.precision_plot = gui.add_uplot(
                data, series, scales=scales, axes=plots.PRECISION_AXES,
                title="log10 precision (red: gated steps)", aspect=1.4, padding=PLOT_PADDING,
                legend=PLOT_LEGEND,
            )
            t, log10_kp, unseen_kp = stiffness_along(s, unseen)
            data, series, scales = plots.stiffness_plot(t, log10_kp, s.time, unseen_kp, s.task.colors)
            self.stiffness_plot = gui.add_uplot(
                data, series, scales=scales, axes=plots.STIFFNESS_AXES,
                title="Robot stiffness: log10 |Kp| of the LQR (shaded: frame not seen)", aspect=1.4,
                padding=PLOT_PADDING, legend=PLOT_LEGEND,
            )
            self.download_button = gui.add_button(
                "Download reproduction (CSV)", icon=viser.Icon.DOWNLOAD,
                hint="The reproduction for the frames as they are now: per step t, the mean and "
                "standard deviation of each output, log10 precision and each frame's importance.",
            )
            self.download_button.on_click(view.guarded(lambda _event: self.download(view)))

    def download(self, view: Any) -> str:
        """Send the current reproduction as CSV to the browser; returns the file name."""
        from workbench.io.exports import reproduction_csv

        s = view.session
        name = f"reproduction-{_time.strftime('%Y%m%dT%H%M%SZ', _time.gmtime())}.csv"
        text = reproduction_csv(s.reproduction, s.task.output_names, s.frame_names)
        view.client.send_file_download(name, text.encode("utf-8"))
        view.set_status(f"Sent {name} to the browser's downloads.")
        return name

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        v = s.versions
        key = (v.dataset, v.model, v.frames, v.time, v.threshold)
        fast = self._drawn.changed("time", key, force, check_only=True) and not self._rate.wait(view, force)
        slow = (self._drawn.changed("stiffness", key, force, check_only=True)
                and not self._stiffness_rate.wait(view, force))
        if not (fast or slow):
            return
        unseen = unseen_steps(s)
        if fast:
            self._drawn.changed("time", key, True)
            self._rate.drawn()
            rep = s.reproduction
            self.importance_plot.data = plots.importance_plot(
                rep.t, rep.importance, s.frame_names, s.task.colors, s.time, unseen
            )[0]
            self.precision_plot.data = plots.precision_plot(
                rep.t, s.log10_precision, s.confidence_gate, s.confidence_threshold, s.time,
                unseen, s.task.colors,
            )[0]
        if slow:
            self._drawn.changed("stiffness", key, True)
            self._stiffness_rate.drawn()
            t, log10_kp, unseen_kp = stiffness_along(s, unseen)
            self.stiffness_plot.data = plots.stiffness_plot(t, log10_kp, s.time, unseen_kp, s.task.colors)[0]


PANEL = PanelSpec("plots", 30, PlotsPanel)
