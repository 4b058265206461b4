"""One line per event for the recording's log view: what the event changed, in words.

The words of each event are its operation's (``text`` of its mark,
:func:`workbench.session.journal.operation`); an event without words shows its arguments.
"""

from __future__ import annotations

from collections.abc import Mapping

from workbench.session import OPERATIONS


def describe(seq: int, name: str, args: Mapping, gated: float | None = None) -> str:
    """The log line of event ``seq``: ``"#3 move_frame: dust_1 moved to (0.52, 0.18), yaw 23 deg"``.

    Parameters
    ----------
    seq, name, args : the event (``seq < 0``: the start of the recording)
    gated : seconds of the reproduction the confidence gate holds the robot, if it changed
    """
    if seq < 0:
        text = "recording started"
    else:
        words = getattr(OPERATIONS.get(name), "text", None)
        try:
            text = f"#{seq} {name}: {words(args)}"
        except (KeyError, TypeError, ValueError, IndexError, AttributeError):  # none, or bad args
            text = f"#{seq} {name} {dict(args)}"
    if gated is not None:
        text += f"; robot waits (gate) {gated:.1f} s" if gated > 0 else "; the gate is open"
    return text
