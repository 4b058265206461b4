"""A first-time researcher's everyday steps with real keyboard and mouse input, at three window
sizes: typed fields apply on Enter only and refuse bad values at the field; observation windows
typed exactly and shaded on the plots; the "every frame seen" path and the gated steps in the
scene; the workspace in view, Reset view, values on hover."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from browser_driver import (
    ACTION_TIMEOUT,
    BIC_TITLE,
    FIT_TIMEOUT,
    IMPORTANCE_TITLE,
    PRECISION_TITLE,
    THROTTLE_MS,
    WorkbenchPage,
    project,
    wait_until,
)

pytestmark = pytest.mark.browser

SIZES = {"1600x1100": (1600, 1100), "1000x700": (1000, 700), "420x850": (420, 850)}
WORKSPACE = ((0.15, 1.0), (-0.6, 0.6))  # the dust table (workbench.tasks.dust)
_VISIBLE_JS = "(name) => window.__viserMutable.nodeRefFromName[name].visible"
_TAG_AT_JS = "([x, y]) => document.elementFromPoint(x, y)?.tagName ?? null"
_LEGEND_JS = """(title) => {
  for (const {chart} of Object.values(window.__viserTestpoints.uplots)) {
    const el = chart.root.querySelector('.u-title');
    if (el && el.textContent.startsWith(title))
      return Array.from(chart.root.querySelectorAll('.u-legend .u-value')).map(e => e.textContent);
  }
  return null;
}"""


@pytest.fixture(params=list(SIZES))
def sized_tab(request: Any, browser: Any, workbench_server: Any) -> Iterator[WorkbenchPage]:
    """The workbench in a fresh tab of the window size ``request.param``."""
    width, height = SIZES[request.param]
    context = browser.new_context(viewport={"width": width, "height": height})
    context.set_default_timeout(ACTION_TIMEOUT * 1000)
    tab = WorkbenchPage(context.new_page(), workbench_server).open()
    tab.dismiss_notifications()  # e.g. the software-WebGL warning
    yield tab
    context.close()
    assert not tab.page_errors, f"uncaught errors in the page: {tab.page_errors}"


def type_into(tab: WorkbenchPage, folder: str, label: str, text: str) -> Any:
    """Click the field, select what it holds, type ``text`` key by key and press Enter."""
    field = tab.field(folder, label)
    tab.page.wait_for_timeout(THROTTLE_MS)  # the previous message has gone out
    field.click()
    field.press("Control+A")
    field.press_sequentially(text, delay=40)
    tab.page.wait_for_timeout(THROTTLE_MS)  # see THROTTLE_MS: the last keystroke reaches the server
    field.press("Enter")
    return field


def refusals(tab: WorkbenchPage) -> list[str]:
    return [n for n in tab.notifications() if n.startswith("Refused")]


def moves(tab: WorkbenchPage) -> list[dict]:
    return [e["args"] for e in tab.events() if e["name"] == "move_frame"]


def test_typed_values_apply_on_enter_and_bad_ones_are_refused_at_the_field(
    sized_tab: WorkbenchPage,
) -> None:
    tab = sized_tab
    type_into(tab, "dust_1", "x [m]", "0.45")
    tab.wait_event("move_frame", lambda a: a["x"] == 0.45)
    # Never per keystroke: "0" (off the table) and "0.4" were not applied, nothing was refused.
    assert [a["x"] for a in moves(tab)] == [0.45]
    assert refusals(tab) == []

    field = type_into(tab, "dust_1", "y [m]", "abc")
    wait_until(lambda: "⚠" in tab.folder("dust_1").inner_text(), "the y field to be marked")
    text = tab.folder("dust_1").inner_text()
    assert "dust_1 y must be a number, got 'abc' (-0.6 to 0.6 m)" in text
    assert field.input_value() == "abc"  # kept until the user fixes it
    wait_until(lambda: len(refusals(tab)) == 1, "one notification")
    assert len(moves(tab)) == 1  # nothing applied

    type_into(tab, "dust_1", "y [m]", "0.3")
    tab.wait_event("move_frame", lambda a: a["y"] == 0.3)
    wait_until(lambda: "⚠" not in tab.folder("dust_1").inner_text(), "the mark to go away")

    type_into(tab, "dust_1", "yaw [deg]", "1e9")  # an exponent is kept, the angle wrapped
    wrapped = (math.radians(1e9) + math.pi) % (2 * math.pi) - math.pi
    event = tab.wait_event("move_frame", lambda a: a["yaw"] != moves(tab)[0]["yaw"])
    assert event["args"]["yaw"] == pytest.approx(wrapped, abs=1e-9)

    # Model inputs: refused with the reason, never clamped or replaced.
    refits = len([e for e in tab.events() if e["name"] == "refit"])
    type_into(tab, "Model", "K", "500")
    wait_until(lambda: "n_components (K) must be 1 to 20, whole number; 500 is out of range"
               in tab.folder("Model").inner_text(), "K marked with its range")
    type_into(tab, "Model", "reg", "-1")
    wait_until(lambda: "reg must be > 0 and <= 1; -1 is out of range"
               in tab.folder("Model").inner_text(), "reg marked with its range")
    tab.click("Model", "Refit")
    wait_until(lambda: "refused" in tab.status(), "the refit to be refused")
    assert len([e for e in tab.events() if e["name"] == "refit"]) == refits
    assert tab.field("Model", "K").input_value() == "500"


def test_observation_window_typed_exactly_labelled_and_shaded_on_both_plots(
    sized_tab: WorkbenchPage,
) -> None:
    tab = sized_tab
    assert "observed throughout (0.0-10.0 s)" in tab.folder("dust_1").inner_text()
    type_into(tab, "dust_1", "seen from [s]", "3")
    tab.wait_event("set_observation_window", lambda a: a == {"name": "dust_1", "t0": 3.0, "t1": 10.0})
    type_into(tab, "dust_1", "seen until [s]", "6")
    tab.wait_event("set_observation_window", lambda a: a == {"name": "dust_1", "t0": 3.0, "t1": 6.0})
    wait_until(lambda: "observed 3.0-6.0 s" in tab.folder("dust_1").inner_text(), "the label")
    for title in (IMPORTANCE_TITLE, PRECISION_TITLE):
        plot = tab.wait_plot(
            title, lambda p: p["data"][p["labels"].index("dust_1 not seen")][-1] == 1.0,
            f"the {title} plot to shade where dust_1 is not seen",
        )
        t, unseen = plot["data"][0], plot["data"][plot["labels"].index("dust_1 not seen")]
        inside, outside = (t > 3.05) & (t < 5.95), (t < 2.95) | (t > 6.05)
        assert (unseen[inside] == 0).all() and (unseen[outside] == 1).all()
        other = plot["data"][plot["labels"].index("dust_2 not seen")]
        assert (other == 0).all()


def test_hidden_frame_shows_the_every_frame_seen_path_and_the_gated_interval_in_red(
    sized_tab: WorkbenchPage,
) -> None:
    tab = sized_tab
    assert not tab.page.evaluate(_VISIBLE_JS, "/reproduction/reference")
    tab.checkbox("dust_1", "observed").uncheck()
    tab.wait_event("set_observed", lambda a: a == {"name": "dust_1", "flag": False})
    wait_until(lambda: tab.page.evaluate(_VISIBLE_JS, "/reproduction/reference"),
               "the every-frame-seen path to show")
    type_into(tab, "Confidence", "gate below log10 precision", "12")
    tab.wait_event("set_confidence_threshold", lambda a: a == {"log10_value": 12.0})
    wait_until(lambda: tab.page.evaluate(_VISIBLE_JS, "/reproduction/gated"),
               "the gated steps to show on the path")
    text = wait_until(lambda: (t := tab.folder("Confidence").inner_text()) and "Gated" in t and t,
                      "the gate readout")
    assert "s, dust_1 not seen" in text
    plot = tab.plot(PRECISION_TITLE)
    gated = plot["data"][plot["labels"].index("gated")]
    assert gated.max() == 1.0
    tab.checkbox("Overlays", "every-frame-seen path").uncheck()
    wait_until(lambda: not tab.page.evaluate(_VISIBLE_JS, "/reproduction/reference"),
               "the toggle to hide the path")


def _table_corners(tab: WorkbenchPage) -> np.ndarray:
    (x0, x1), (y0, y1) = WORKSPACE
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    return project(tab.camera(), corners)


def test_the_workspace_is_in_view_reset_view_restores_it_and_hover_shows_values(
    sized_tab: WorkbenchPage,
) -> None:
    tab = sized_tab
    x, y, width, height = tab.camera()["rect"]

    def in_view() -> list | None:
        corners = _table_corners(tab)
        inside = ((corners[:, 0] >= x) & (corners[:, 0] <= x + width)
                  & (corners[:, 1] >= y) & (corners[:, 1] <= y + height)).all()
        return [corners] if inside else None

    framed = wait_until(in_view, "the whole table to be in the canvas")[0]
    if width >= 900:  # a docked panel: the table is not under it
        panel = tab.folder("Playback").bounding_box()
        assert framed[:, 0].max() < panel["x"]
    # Orbit the camera with the mouse on an empty part of the canvas, then Reset view.
    start = (x + 0.85 * width, y + 0.05 * height)
    assert tab.page.evaluate(_TAG_AT_JS, start) == "CANVAS", "the orbit would not start on the canvas"
    tab.mouse_drag(start, (x + 0.6 * width, y + 0.25 * height))
    wait_until(lambda: np.abs(_table_corners(tab) - framed).max() > 20, "the camera to move")
    tab.click("Playback", "Reset view")
    wait_until(lambda: np.abs(_table_corners(tab) - framed).max() < 2, "the camera to come back")
    # Hovering a plot shows the values under the cursor in its legend.
    chart = tab.page.locator(".u-over").first
    chart.scroll_into_view_if_needed()
    box = chart.bounding_box()
    tab.page.mouse.move(box["x"] + 0.5 * box["width"], box["y"] + 0.5 * box["height"])
    values = wait_until(
        lambda: (v := tab.page.evaluate(_LEGEND_JS, IMPORTANCE_TITLE)) and "--" not in v[1] and v,
        "the legend to show values",
    )
    assert float(values[0]) == pytest.approx(5.0, abs=1.0)  # the time under the cursor


def test_bic_range_typed_and_use_k_applies_the_advice(tab: WorkbenchPage) -> None:
    tab.dismiss_notifications()
    type_into(tab, "Model", "BIC from K", "3")
    type_into(tab, "Model", "BIC to K", "5")
    tab.click("Model", "Compute BIC")
    plot = tab.wait_plot(BIC_TITLE, lambda p: p["title"].startswith("BIC, best K ="),
                         "the BIC plot", timeout=FIT_TIMEOUT)
    assert sorted({int(k) for k in plot["data"][0]}) == [3, 4, 5]
    best = int(plot["title"].rsplit("=", 1)[1])
    tab.click("Model", f"Use K = {best}")
    tab.wait_event("refit", lambda a: a["n_components"] == best)


def test_clicking_the_path_sets_the_time_to_the_nearest_step(tab: WorkbenchPage) -> None:
    path = tab.trajectory()  # (T, 3): one point per step over 0-10 s
    times = np.linspace(0.0, 10.0, len(path))
    pixels = project(tab.camera(), path)
    frames = project(tab.camera(), np.array(
        [tab.drawn_matrix(f"/frames/{n}")[:3, 3] for n in ("dust_pan", "dust_1", "dust_2")]))
    steps = np.arange(len(path))

    def isolation(k: int) -> float:  # pixels to the path's other parts and to any frame's gizmo
        others = pixels[np.abs(steps - k) > 10]
        return min(np.linalg.norm(others - pixels[k], axis=1).min(),
                   np.linalg.norm(frames - pixels[k], axis=1).min() / 3)

    k = max(range(20, len(path) - 20), key=isolation)
    assert isolation(k) > 15, "no part of the path stands alone on the screen"
    tab.page.mouse.click(*(float(v) for v in pixels[k]))
    t = tab.wait_event("set_time", lambda a: a["t"] > 0)["args"]["t"]
    assert abs(t - times[k]) <= 3 * (times[1] - times[0])  # within three steps
    wait_until(lambda: abs(float(tab.number("Playback", "Time [s]")) - t) < 0.03,
               "the time slider to show the clicked time")


_FIXED_ANCESTOR_JS = """(el) => {
  for (let e = el; e; e = e.parentElement) {
    if (getComputedStyle(e).position === 'fixed') {
      const r = e.getBoundingClientRect();
      return {x: r.x, y: r.y, width: r.width, height: r.height};
    }
  }
  return null;
}"""


def test_a_phone_sized_window_shows_the_pan_and_the_broom_clear_of_the_controls(
    browser: Any, workbench_server: Any,
) -> None:
    """At 420x850 viser shows the controls as a bottom sheet over the canvas; the camera frames
    the table above it, so the pan, the broom and every table corner are outside the sheet."""
    context = browser.new_context(viewport={"width": 420, "height": 850})
    context.set_default_timeout(ACTION_TIMEOUT * 1000)
    try:
        tab = WorkbenchPage(context.new_page(), workbench_server).open()
        tab.dismiss_notifications()
        sheet = tab.folder("Playback").evaluate(_FIXED_ANCESTOR_JS)
        assert sheet is not None and sheet["height"] > 300, "the controls are not a bottom sheet"

        def clear_of_the_sheet() -> list | None:
            points = np.vstack([
                project(tab.camera(), [tab.drawn_matrix(node)[:3, 3] for node in
                                       ("/frames/dust_pan", "/tool")]),
                _table_corners(tab),
            ])
            under = ((points[:, 0] >= sheet["x"]) & (points[:, 1] >= sheet["y"])).any()
            on_canvas = ((points >= 0) & (points <= (420, 850))).all()
            return [points] if on_canvas and not under else None

        wait_until(clear_of_the_sheet, "the pan, the broom and the table above the bottom sheet")
        tab.click("Playback", "Reset view")  # Reset view keeps them clear
        wait_until(clear_of_the_sheet, "the same framing after Reset view")
    finally:
        context.close()
