"""Confidence panel: the gate threshold (log10 precision, a typed field), where the gate is
closed and which frame matters there, and the novelty of the frame placement (the readouts at
most at 10 Hz while a frame is dragged: :mod:`workbench.server.drag_rate`)."""

from __future__ import annotations

from typing import Any

from workbench.server.drag_rate import DragRate
from workbench.server.panels import Drawn, PanelSpec, hints
from workbench.server.panels.fields import TypedField
from workbench.server.props import assign
from workbench.session.limits import input_limits

MAX_INTERVALS = 4  # the readout names at most this many gated intervals


def threshold_note(set_by_user: bool, threshold: float, default: float) -> str:
    """Whose the gate threshold is: the user's (Reset keeps it), this model's default, or the
    default of the model before a refit (a threshold nobody set is never called the user's)."""
    if set_by_user:
        return f"Your threshold: Reset keeps it, Reset all restores the default ({default:g})."
    if threshold == default:
        return "Default threshold: one decade below the least precise step with every frame seen."
    return (f"Default threshold of the model before the refit; Reset sets this model's ({default:g}): "
            "one decade below its least precise step with every frame seen.")


def gate_text(session: Any) -> str:
    """Where the robot should wait, in words: ``"Gated 2.1-3.8 s, dust_1 not seen (34 of 200
    steps)."``, or that nothing is gated."""
    intervals = session.gated_intervals()
    if not intervals:
        return "No step gated: the reproduction is confident throughout."
    steps = sum(i.steps for i in intervals)
    shown = "; ".join(i.text for i in intervals[:MAX_INTERVALS])
    more = f"; and {len(intervals) - MAX_INTERVALS} more" if len(intervals) > MAX_INTERVALS else ""
    return (
        f"**Gated {shown}{more}** ({steps} of {len(session.t)} steps): the robot should wait "
        "there (red on the path)."
    )


def novelty_text(session: Any) -> str:
    """The novelty of the frame placement in words (empty when it is like the demonstrations')."""
    novelty = session.novelty
    if not novelty.novel:
        return ""
    gate = (
        " The gate is closed where these frames are seen." if session.novelty_gate
        else " Precision does not see this; tick below to let it close the gate."
    )
    return f"**Unlike the demonstrations:** {novelty.message}.{gate}"


class ConfidencePanel:
    """Threshold field, the gate readout, the novelty readout and its gate option."""

    def __init__(self, view: Any) -> None:
        gui, s = view.client.gui, view.session
        self.view = view
        self._drawn = Drawn()
        self._rate = DragRate()
        with gui.add_folder("Confidence"):
            self.threshold_field = TypedField(
                gui, "gate below log10 precision", s.confidence_threshold,
                input_limits(s)["threshold"], self._set_threshold, view.refuse, digits=2,
                hint=hints.GATE,
            )
            self.threshold_note = gui.add_markdown("")
            self.gate_info = gui.add_markdown("")
            self.novelty_info = gui.add_markdown("", visible=False)
            self.novelty_gate_box = gui.add_checkbox(
                "novel placement closes the gate", initial_value=s.novelty_gate,
                hint=hints.NOVELTY_GATE,
            )
            self.novelty_gate_box.on_update(view.guarded(self._on_novelty_gate))

    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        v = s.versions
        key = (v.dataset, v.model, v.frames, v.threshold)
        if not self._drawn.changed("gate", key, force, check_only=True) or self._rate.wait(view, force):
            return  # unchanged, or a frame is dragged and the readout keeps its 10 Hz
        self._drawn.changed("gate", key, True)
        self._rate.drawn()
        self.threshold_field.show(s.confidence_threshold)
        assign(self.threshold_note, content=threshold_note(
            s.threshold_set_by_user, s.confidence_threshold, s.default_confidence_threshold
        ))
        assign(self.gate_info, content=gate_text(s))
        novelty = novelty_text(s)
        assign(self.novelty_info, content=novelty, visible=bool(novelty))
        view.sync(self.novelty_gate_box, s.novelty_gate)

    def _set_threshold(self, value: float) -> None:
        self.view.session.set_confidence_threshold(value)
        self.view.request_render()

    def _on_novelty_gate(self, _event: Any) -> None:
        self.view.session.set_novelty_gate(bool(self.novelty_gate_box.value))
        self.view.request_render()


PANEL = PanelSpec("confidence", 40, ConfidencePanel)
