"""The rate of a view's costly outputs while a frame is dragged.

A drag is answered at every gizmo update (the frame's pose, its fields and the trajectory), but
what a person cannot follow at 20 Hz waits: the plots, the flow tube and the confidence readout
are redrawn at most every :data:`DRAG_PERIOD` (10 Hz), the LQR's stiffness (the costliest plot)
every :data:`DRAG_STIFFNESS_PERIOD` (2 Hz). A skipped redraw asks for a later render, so the newest data
follows within the period; the drag's end always draws the final state at once.

A throttled output is drawn by the later render it asked for, between two drags, rather than by
a drag's own render: the drag's answer does not wait for it (a lone tab's p95 8 ms against 13 ms
when a drag's render drew the outputs that were due). A later render is dropped when a render
before it drew what it was for (``ClientView.request_render_later``).
"""

from __future__ import annotations

import math
import time as _time
from typing import Any

DRAG_PERIOD = 0.1
"""While a frame is dragged, the plots, the flow tube and the confidence readout are redrawn at
most once in this many seconds (10 Hz, what the eye follows)."""
DRAG_STIFFNESS_PERIOD = 0.5
"""The same for the stiffness plot: its LQR recursion is the costliest output of a drag."""
DRAG_PATIENCE = 0.5
"""While other tabs wait for the server (many tabs dragging at once), a throttled output waits for
a free moment, up to this many seconds after its last redraw: the drags are answered first."""
DRAG_STIFFNESS_PATIENCE = 2.0
"""The same for the stiffness plot (a patience equal to its period would never make it wait):
under eight dragging tabs its LQR recursions were 8 % of the server's work."""
clock = _time.monotonic
"""The clock of the periods (seconds); tests replace it."""


class DragRate:
    """When one throttled output of a view may be redrawn during a drag.

    Parameters
    ----------
    period : seconds between two redraws while dragging
    patience : seconds after the last redraw up to which it gives way to other tabs' work
    key : the key of the later render it asks for (outputs of different periods use different
        keys, so that a long wait never holds up a shorter one)
    """

    def __init__(self, period: float = DRAG_PERIOD, patience: float = DRAG_PATIENCE,
                 key: str = "render-later") -> None:
        self.period = period
        self.key = key
        self.patience = patience
        self.drawn_at = -math.inf
        """``clock()`` of the last redraw."""

    def wait(self, view: Any, force: bool = False) -> bool:
        """True when the output should not be redrawn now: a frame is dragged (``view.dragging``),
        not ``force``, and its period is not over (or other tabs wait and its patience is not
        over). A later render of ``view`` is then requested, for the
        newest data."""
        if force or not view.dragging:
            return False
        since = clock() - self.drawn_at
        if since < self.period:
            view.request_render_later(self.period - since, self.key)
            return True
        if since < self.patience and view.others_waiting:
            view.request_render_later(min(self.period, self.patience - since), self.key)
            return True
        return False

    def drawn(self) -> None:
        """Note that the output was redrawn now."""
        self.drawn_at = clock()
