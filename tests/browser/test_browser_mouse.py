"""Real mouse input on the 3D canvas: dragging a frame's gizmo, teaching a take by dragging the
tool, and a pbdlib dataset (Data02.mat) served with its two frames and a 2-D trajectory.

The mouse presses a gizmo's translation arrow where the page's own camera projects it (the
arrow's length is the gizmo's scale, read from the page's scene tree).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from browser_driver import (
    ACTION_TIMEOUT,
    FIT_TIMEOUT,
    IMPORTANCE_TITLE,
    VIEWPORT,
    WorkbenchPage,
    WorkbenchServer,
    project,
    wait_until,
)

from workbench.tasks.dust import TABLE_X, TABLE_Y

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _pbdlib import pbdlib_file  # noqa: E402

pytestmark = pytest.mark.browser



def test_dragging_a_frame_gizmo_moves_the_frame_its_fields_and_the_trajectory(
    tab: WorkbenchPage,
) -> None:
    tab.dismiss_notifications()
    x0, y0, yaw0 = tab.drawn_pose("/frames/dust_1/shape")
    trajectory = tab.trajectory()

    tab.drag_gizmo_arrow("/frames/dust_1", 0, 80, steps=10)  # along dust_1's own x axis

    event = tab.wait_event("move_frame", lambda a: a["name"] == "dust_1")
    moved = wait_until(
        lambda: (p := tab.drawn_pose("/frames/dust_1/shape")) and np.hypot(p[0] - x0, p[1] - y0) > 0.03
        and p, "the dust_1 shape to move with the mouse",
    )
    # Along the arrow: the displacement is parallel to the frame's x axis, the yaw unchanged.
    dx, dy = np.subtract(moved[:2], (x0, y0)) / np.hypot(moved[0] - x0, moved[1] - y0)
    assert abs(dx * np.sin(yaw0) - dy * np.cos(yaw0)) < 0.05  # no sideways component
    assert moved[2] == pytest.approx(yaw0, abs=1e-6)
    last = wait_until(lambda: [e for e in tab.events() if e["name"] == "move_frame"][-1:]
                      and tab.events()[-1], "the last move_frame")
    assert event["args"]["name"] == "dust_1"
    wait_until(lambda: abs(float(tab.number("dust_1", "x [m]")) - last["args"]["x"]) < 1e-3,
               "the x field to show the dragged pose")
    assert float(tab.number("dust_1", "y [m]")) == pytest.approx(last["args"]["y"], abs=1e-3)
    wait_until(lambda: np.abs(tab.trajectory() - trajectory).max() > 0.02,
               "the trajectory to follow the dragged frame")


def _edge_along(x: float, y: float, dx: float, dy: float) -> float:
    """Offset along ``(dx, dy)`` from ``(x, y)`` to the table edge, by a slow march in 0.1 mm
    steps (an independent path from the server's line-rectangle intersection)."""
    (x0, x1), (y0, y1) = TABLE_X, TABLE_Y
    s = 0.0
    while x0 <= x + (s + 1e-4) * dx <= x1 and y0 <= y + (s + 1e-4) * dy <= y1:
        s += 1e-4
    return s


def _press_and_hold(tab: WorkbenchPage, start: np.ndarray, end: np.ndarray, steps: int = 12) -> None:
    mouse = tab.page.mouse
    mouse.move(float(start[0]), float(start[1]))
    mouse.down()
    for k in range(1, steps + 1):
        mouse.move(*(float(v) for v in start + k / steps * (end - start)))


def _drag_arrow_past_the_edge(tab: WorkbenchPage, axis: int, past: float, leg: str) -> None:
    """Drag dust_1's ``axis`` arrow (0 x, 1 y) with the mouse ``past`` metres beyond the table
    edge (a negative ``past``: that far back, inside); check where the gizmo sits while the button
    is held and after the release."""
    x, y, yaw = tab.drawn_pose("/frames/dust_1")
    c, s = np.cos(yaw), np.sin(yaw)
    direction = np.array([c, s] if axis == 0 else [-s, c])
    edge = _edge_along(x, y, *direction)
    offset = edge + past if past > 0 else past  # where the mouse goes, along the arrow
    grip = tab.gizmo_arrow("/frames/dust_1", axis)  # pressed at 0.9 of the arrow ...
    scale = tab.page.evaluate(
        "() => window.__viserSceneTree.getState()['/frames/dust_1'].message.props.scale")
    pressed = tab.drawn_matrix("/frames/dust_1")[:3, 3] + 0.9 * scale * np.r_[direction, 0.0]
    # ... and moved to where that point of the arrow would be, offset along the arrow
    _press_and_hold(tab, grip, project(tab.camera(), pressed + offset * np.r_[direction, 0.0])[0])
    expected = (x + min(offset, edge) * direction[0], y + min(offset, edge) * direction[1])

    def at_expected() -> tuple | None:
        p = tab.drawn_pose("/frames/dust_1")
        return p if np.hypot(p[0] - expected[0], p[1] - expected[1]) < 0.01 else None

    held = wait_until(at_expected, f"{leg}: the gizmo to sit at {expected} while held")
    tab.page.mouse.up()
    event = tab.wait_event("move_frame", lambda a: abs(a["x"] - expected[0]) < 0.01
                           and abs(a["y"] - expected[1]) < 0.01)
    assert event["args"]["name"] == "dust_1"
    tab.page.wait_for_timeout(500)  # a snap back after the release would show by now
    released = tab.drawn_pose("/frames/dust_1")
    assert np.hypot(released[0] - held[0], released[1] - held[1]) < 1e-3
    assert released[2] == pytest.approx(yaw, abs=1e-6)


def test_a_gizmo_dragged_past_the_table_edge_stops_there_while_dragging_and_after(
    tab: WorkbenchPage,
) -> None:
    tab.dismiss_notifications()
    _drag_arrow_past_the_edge(tab, 0, 0.25, "out along x")
    assert tab.drawn_pose("/frames/dust_1")[0] == pytest.approx(TABLE_X[1], abs=2e-3)
    _drag_arrow_past_the_edge(tab, 0, -0.2, "back inside")
    _drag_arrow_past_the_edge(tab, 0, 0.25, "out along x again")
    # Turned and moved by typing (the page's drag travel does not change), then out along y.
    tab.set_number("dust_1", "yaw [deg]", 60)
    tab.set_number("dust_1", "x [m]", 0.6)
    wait_until(lambda: (p := tab.drawn_pose("/frames/dust_1")) and abs(p[0] - 0.6) < 1e-3
               and abs(p[2] - np.radians(60)) < 1e-3, "the typed pose on the gizmo")
    _drag_arrow_past_the_edge(tab, 1, 0.2, "out along y after a turn")


def test_a_take_dragged_with_the_tool_is_kept_listed_refitted_and_recorded(
    tab: WorkbenchPage,
) -> None:
    tab.dismiss_notifications()
    n_before = len(tab.folder("Teach").inner_text().split(": dataset,")) - 1
    assert n_before > 0, tab.folder("Teach").inner_text()
    tab.click("Teach", "Record")
    wait_until(lambda: tab.page.evaluate(
        "() => { const o = window.__viserMutable.nodeRefFromName['/teach/tool'];"
        " return !!o && o.visible; }"), "the tool's gizmo to appear")
    start = tab.drawn_pose("/tool")
    tab.drag_gizmo_arrow("/teach/tool", 0, 120, pause_ms=25, steps=8)  # forward across the table
    tab.drag_gizmo_arrow("/teach/tool", 1, 100, pause_ms=25, steps=8)  # then sideways
    end = wait_until(lambda: (p := tab.drawn_pose("/tool")) and np.hypot(
        p[0] - start[0], p[1] - start[1]) > 0.1 and p, "the broom to follow its gizmo")
    tab.click("Teach", "Stop")
    wait_until(lambda: "resampled to 200 steps" in tab.folder("Teach").inner_text(),
               "the take's summary")
    tab.click("Teach", "Keep")
    n = n_before + 1
    wait_until(lambda: f"{n}: taught" in tab.folder("Teach").inner_text(),
               "the taught demonstration in the list", timeout=FIT_TIMEOUT)
    wait_until(lambda: f"{n} demonstrations" in tab.folder("Model").inner_text(),
               "the model readout to count it", timeout=FIT_TIMEOUT)
    event = tab.wait_event("add_demonstration")
    samples = np.asarray(event["args"]["samples"])
    assert samples.shape == (200, 5)
    np.testing.assert_allclose(samples[[0, -1], 0], [0.0, 10.0])
    # The taught path runs from where the tool was to where the mouse left it.
    np.testing.assert_allclose(samples[0, 1:3], start[:2], atol=0.01)
    np.testing.assert_allclose(samples[-1, 1:3], end[:2], atol=0.01)
    # Both drags moved it: forward along the tool's x arrow, then sideways along its y arrow.
    heading = samples[0, 4]
    forward, sideways = np.array([[np.cos(heading), np.sin(heading)],
                                  [-np.sin(heading), np.cos(heading)]]) @ (samples[-1, 1:3] - samples[0, 1:3])
    assert forward > 0.05 and sideways > 0.05, (forward, sideways)


@pytest.fixture(scope="module")
def data02_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WorkbenchServer]:
    """``workbench serve Data02.mat`` (pbdlib's planar demonstrations, two frames)."""
    path = pbdlib_file("Data02.mat")
    server = WorkbenchServer(tmp_path_factory.mktemp("data02") / "sessions", [str(path)]).start()
    try:
        yield server
    finally:
        code = server.stop()
    assert code == 0, "".join(server.output)


def test_data02_shows_its_two_frames_and_a_planar_trajectory(
    browser: Any, data02_server: WorkbenchServer
) -> None:
    context = browser.new_context(viewport=VIEWPORT)
    context.set_default_timeout(ACTION_TIMEOUT * 1000)
    try:
        tab = WorkbenchPage(context.new_page(), data02_server).open()
        series = {n for n in tab.importance() if not n.endswith(" not seen")}  # shading bands
        assert series == {"t", "frame_1", "frame_2", "now"}
        for name in ("frame_1", "frame_2"):
            tab.frame_pose(name)  # each frame has its transform control
            assert tab.scene_label(f"/frames/{name}/label") == name
        points = tab.trajectory()
        assert len(points) == 200
        assert np.ptp(points[:, 2]) < 1e-9  # flat: a 2-D trajectory on the workspace
        assert np.ptp(points[:, 0]) > 0.5 and np.ptp(points[:, 1]) > 0.5
        state = tab.page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
        assert "/workspace" in state and "/table" not in state
        plot = tab.plot(IMPORTANCE_TITLE)
        assert plot["data"][0][0] == pytest.approx(0.01) and plot["data"][0][-1] == pytest.approx(2.0)
        assert not tab.page_errors
    finally:
        context.close()
