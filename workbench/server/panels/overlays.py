"""Overlays panel: which optional layers the scene shows (tube, orientation, demonstrations,
frame Gaussians) and the Gaussians readout."""

from __future__ import annotations

from typing import Any

from workbench.server.panels import PanelSpec, hints
from workbench.server.props import assign

GAUSSIANS_HINT = (
    "The 1-sigma ellipse (xy block of the covariance) of each of the K Gaussians of each frame, "
    "placed by the frame's current pose (paper Fig. 3). A wide ellipse is the truth, not a "
    "drawing error: in that phase of the movement the frame does not constrain the position."
)


class OverlaysPanel:
    """Overlay toggles; the scene reads :attr:`state` and the view redraws on a change."""

    def __init__(self, view: Any) -> None:
        gui, task = view.client.gui, view.session.task
        with gui.add_folder("Overlays", expand_by_default=False):
            self.show_reference = gui.add_checkbox(
                "every-frame-seen path", initial_value=True, hint=hints.REFERENCE
            )
            self.show_tube = gui.add_checkbox("flow tube", initial_value=True)
            label = f"{task.tool.name} orientation"
            self.show_segments = gui.add_checkbox(
                label, initial_value=True, visible=task.heading_dim is not None
            )
            self.show_demos = gui.add_checkbox("demonstrations", initial_value=False)
            self.show_gaussians = gui.add_checkbox(
                "frame Gaussians (Fig. 3)", initial_value=False, hint=GAUSSIANS_HINT
            )
            self.gaussians_info = gui.add_markdown("", visible=False)
            for box in (self.show_reference, self.show_tube, self.show_segments, self.show_demos,
                        self.show_gaussians):
                box.on_update(view.guarded(lambda _e: view.request_render()))

    @property
    def state(self) -> tuple[bool, bool, bool, bool]:
        """``(tube, orientation, demonstrations, gaussians)`` shown."""
        return (
            bool(self.show_tube.value), bool(self.show_segments.value),
            bool(self.show_demos.value), bool(self.show_gaussians.value),
        )

    def draw(self, view: Any, force: bool) -> None:
        """The Gaussians readout (the scene draws the layers themselves)."""

    def show_widest(self, widest: dict[str, float] | None, unit: str = "m") -> None:
        """Show the widest semi-axis of each frame's Gaussians (None hides the readout), in cm
        when the position unit is metres."""
        assign(self.gaussians_info, visible=widest is not None)
        if widest is not None:
            def size(r: float) -> str:
                return f"{r * 100:.0f} cm" if unit == "m" else f"{r:.3g}" + (f" {unit}" if unit else "")

            assign(self.gaussians_info, content=(
                "1-sigma ellipses (xy). Widest semi-axis: "
                + ", ".join(f"{name} {size(r)}" for name, r in widest.items())
                + ". A wide ellipse: that frame does not constrain that phase."
            ))


PANEL = PanelSpec("overlays", 60, OverlaysPanel)
