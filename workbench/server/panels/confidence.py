"""Confidence panel: the gate threshold (log10 precision) and the gate readout."""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.server.panels import Drawn


class ConfidencePanel:
    """Threshold field and how many steps the gate holds the robot."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        self.view = view
        self._drawn = Drawn()
        with gui.add_folder("Confidence"):
            self.threshold_field = gui.add_number(
                "gate below log10 precision", s.confidence_threshold, step=0.1
            )
            self.threshold_field.on_update(view.guarded(self._on_threshold))
            self.gate_info = gui.add_markdown("")

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        v = s.versions
        if not self._drawn.changed("gate", (v.dataset, v.model, v.frames, v.threshold), force):
            return
        view.sync(self.threshold_field, s.confidence_threshold)
        gate = s.confidence_gate
        t = s.reproduction.t
        dt = float(np.mean(np.diff(t))) if len(t) > 1 else 0.0
        self.gate_info.content = (
            f"{int(gate.sum())} of {len(gate)} steps gated ({gate.sum() * dt:.1f} s): "
            "the robot should wait there."
            if gate.any() else "No step gated: the reproduction is confident throughout."
        )

    def _on_threshold(self, _event: Any) -> None:
        self.view.session.set_confidence_threshold(float(self.threshold_field.value))
        self.view.request_render()
