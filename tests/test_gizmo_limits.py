"""Gizmo translation limits that stop a dragged frame at the workspace edge, and the step a click
on the path points at, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.server.gizmo_limits import FREE, GizmoTravel, line_span
from workbench.server.path_click import nearest_step

BOX = ((0.0, 1.0), (-1.0, 1.0))


def test_line_span_by_hand() -> None:
    assert line_span(0.5, 0.0, 1.0, 0.0, BOX) == (-0.5, 0.5)
    # (0.6, 0.8) from (0.5, 0): x leaves at +-0.5 / 0.6 before y at +-1 / 0.8
    low, high = line_span(0.5, 0.0, 0.6, 0.8, BOX)
    assert (low, high) == (pytest.approx(-0.5 / 0.6), pytest.approx(0.5 / 0.6))
    assert line_span(1.0, 0.2, 0.0, 1.0, BOX) == (pytest.approx(-1.2), pytest.approx(0.8))  # on the edge
    assert line_span(1.0, 0.2, 1.0, 0.0, BOX) == (-1.0, 0.0)  # at the edge, facing out


def test_travel_follows_the_drags_along_the_start_axes() -> None:
    travel = GizmoTravel()
    assert travel.limits((0.5, 0.0, 0.0), BOX) == ((-0.5, 0.5), (-1.0, 1.0), FREE)
    travel.start((0.5, 0.0, 0.02), math.pi / 2)  # turned a quarter: its x axis is the table's y
    travel.end((0.5, 0.3, 0.02))
    assert travel.travel == [pytest.approx(0.3), pytest.approx(0.0)]
    # x axis (0, 1) from y = 0.3: offsets -1.3 to 0.7, plus the travel 0.3;
    # y axis (-1, 0) from x = 0.5: offsets -0.5 to 0.5
    (x_low, x_high), (y_low, y_high), z = travel.limits((0.5, 0.3, math.pi / 2), BOX)
    assert (x_low, x_high) == (pytest.approx(-1.0), pytest.approx(1.0))
    assert (y_low, y_high) == (pytest.approx(-0.5), pytest.approx(0.5)) and z == FREE
    travel.start((0.5, 0.3, 0.02), 0.0)
    travel.end((0.5, 0.3, 0.02))  # a rotation drag: no travel
    travel.end((0.9, 0.3, 0.02))  # an end without its start changes nothing
    assert travel.travel == [pytest.approx(0.3), pytest.approx(0.0)]


def test_nearest_step_to_a_click_ray_by_hand() -> None:
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 1.0]])
    assert nearest_step(points, (1.2, 5.0, 0.0), (0.0, -3.0, 0.0)) == 1  # straight down past x = 1.2
    # a slanted ray from (2.9, -2, 2) along (0, 1, -1): it passes point 2 at (2.9, 0, 0), 0.9
    # away, and point 3 at (2.9, 0.5, 0.5), sqrt(0.01 + 0.25 + 0.25) = 0.71 away
    assert nearest_step(points, (2.9, -2.0, 2.0), (0.0, 1.0, -1.0)) == 3
    assert nearest_step(points, (1.2, 5.0, 0.0), (0.0, 1.0, 0.0)) == 1  # pointing away: the origin counts
    with pytest.raises(ValueError, match="non-zero"):
        nearest_step(points, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"\(T, 3\)"):
        nearest_step(np.zeros((0, 3)), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
