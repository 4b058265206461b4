"""Translation limits that stop a frame's gizmo at the workspace edge while it is dragged.

viser's transform control is drei's ``PivotControls``. Its ``translationLimits`` do not bound
the gizmo's position: they bound a per-axis **travel** the page keeps for each control (drei's
``translation`` ref, ``[0, 0, 0]`` when the control mounts). Every arrow or plane drag adds to
it the offset dragged along the gizmo's own x and y axes *as they were when the drag started*;
rotating adds nothing, and a pose the server sets does not change it. A drag is stopped where
``travel`` would leave ``[low, high]`` on an axis (drei ``AxisArrow`` / ``PlaneSlider``,
``onPointerMove``).

So the server mirrors that travel (:class:`GizmoTravel`: it sees every drag's start and end
pose) and, whenever a frame's pose is set, sends the limits that put the workspace edge where
the gizmo's arrows leave it: along the frame's x axis from its current position the workspace
spans offsets ``[s_low, s_high]`` (:func:`line_span`), so the x limits are
``travel_x + [s_low, s_high]``; the same for y. An arrow drag then stops exactly at the edge.
A plane drag of a turned frame can still leave the workspace near a corner (per-axis limits
bound a box in the frame's axes, not the table's rectangle): the Session clamps that pose, and
the gizmo is put back when the drag ends.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["FREE", "GizmoTravel", "line_span"]

FREE = (-1000.0, 1000.0)
"""viser's default limits: an axis the workspace does not bound (the gizmo's z)."""


def line_span(
    x: float, y: float, dx: float, dy: float,
    workspace: tuple[tuple[float, float], tuple[float, float]],
) -> tuple[float, float]:
    """Offsets ``s`` with ``(x + s dx, y + s dy)`` inside the workspace rectangle.

    Parameters
    ----------
    x, y : a point inside the workspace (task units)
    dx, dy : a unit direction
    workspace : ``((x0, x1), (y0, y1))``

    Returns
    -------
    ``(s_low, s_high)`` with ``s_low <= 0 <= s_high``.
    """
    low, high = -math.inf, math.inf
    for p, d, (p0, p1) in ((x, dx, workspace[0]), (y, dy, workspace[1])):
        if abs(d) < 1e-12:  # moving along the edge: this side does not bound it
            continue
        a, b = (p0 - p) / d, (p1 - p) / d
        low, high = max(low, min(a, b)), min(high, max(a, b))
    return min(low, 0.0), max(high, 0.0)


class GizmoTravel:
    """The page's per-axis travel of one transform control (see the module docstring)."""

    def __init__(self) -> None:
        self.travel = [0.0, 0.0]
        self._start: tuple[float, float, float] | None = None

    def start(self, position: Sequence[float], yaw: float) -> None:
        """A drag starts with the gizmo at ``position`` (3,), turned by ``yaw`` (rad)."""
        self._start = (float(position[0]), float(position[1]), float(yaw))

    def end(self, position: Sequence[float]) -> None:
        """The drag ended with the gizmo at ``position`` (3,), as the page reported it: the
        offset is added to the travel along the axes the drag started with."""
        if self._start is None:  # an end without a start (e.g. the page reloaded mid-drag)
            return
        x0, y0, yaw = self._start
        dx, dy = float(position[0]) - x0, float(position[1]) - y0
        c, s = math.cos(yaw), math.sin(yaw)
        self.travel[0] += c * dx + s * dy
        self.travel[1] += -s * dx + c * dy
        self._start = None

    def limits(
        self, pose: Sequence[float], workspace: tuple[tuple[float, float], tuple[float, float]]
    ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """viser ``translation_limits`` for the gizmo at ``pose = (x, y, yaw)``: its arrows stop
        at the workspace edge."""
        x, y, yaw = (float(v) for v in pose)
        c, s = math.cos(yaw), math.sin(yaw)
        along_x = line_span(x, y, c, s, workspace)
        along_y = line_span(x, y, -s, c, workspace)
        return (
            (self.travel[0] + along_x[0], self.travel[0] + along_x[1]),
            (self.travel[1] + along_y[0], self.travel[1] + along_y[1]),
            FREE,
        )
