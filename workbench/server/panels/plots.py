"""Plots panel: frame importance and log10 precision over the reproduction, the current time
marked (data built by :mod:`workbench.server.plots`)."""

from __future__ import annotations

from typing import Any

from workbench.server import plots
from workbench.server.panels import Drawn

PLOT_PADDING = (12, 24, 0, 0)  # top, right, bottom, left (px): room for the top tick label
PLOT_LEGEND = {"live": False}  # a plain legend (no "--" values under the cursor)


class PlotsPanel:
    """The importance plot (one line per frame, in the task's colours) and the precision plot."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        self._drawn = Drawn()
        rep = s.reproduction
        with gui.add_folder("Plots"):
            data, series, scales = plots.importance_plot(
                rep.t, rep.importance, s.frame_names, s.task.colors, s.time
            )
            self.importance_plot = gui.add_uplot(
                data, series, scales=scales, title="Frame importance", aspect=1.6,
                padding=PLOT_PADDING, legend=PLOT_LEGEND,
            )
            data, series, scales = plots.precision_plot(
                rep.t, s.log10_precision, s.confidence_gate, s.confidence_threshold, s.time
            )
            self.precision_plot = gui.add_uplot(
                data, series, scales=scales, title="log10 precision (gated steps shaded)",
                aspect=1.6, padding=PLOT_PADDING, legend=PLOT_LEGEND,
            )

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        v = s.versions
        if not self._drawn.changed("time", (v.dataset, v.model, v.frames, v.time, v.threshold), force):
            return
        rep = s.reproduction
        self.importance_plot.data = plots.importance_plot(
            rep.t, rep.importance, s.frame_names, s.task.colors, s.time
        )[0]
        self.precision_plot.data = plots.precision_plot(
            rep.t, s.log10_precision, s.confidence_gate, s.confidence_threshold, s.time
        )[0]
