"""The page loads, connects and shows the workbench; a refused input is explained on the page."""

from __future__ import annotations

import numpy as np
import pytest
from browser_driver import IMPORTANCE_TITLE, PRECISION_TITLE, WorkbenchPage, wait_until

from workbench.tasks import dust

pytestmark = pytest.mark.browser

FRAMES = ("dust_pan", "dust_1", "dust_2")


def test_page_loads_connects_renders_and_shows_panels(tab: WorkbenchPage) -> None:
    page = tab.page
    # Connected: the server built this tab's panels and opened a recorded session for it.
    assert tab.status() == "Status: Ready."
    assert (tab.session_folder / "events.jsonl").read_text().startswith('{"kind":"header"')

    # The 3D canvas shows a scene, not a blank area: many colours with a real spread.
    tab.dismiss_notifications()
    pixels = wait_until(
        lambda: (p := tab.canvas_pixels()).std() > 10 and [p], "the 3D canvas to show the scene"
    )[0]
    assert pixels.shape[0] > 300 and pixels.shape[1] > 500
    colours = np.unique(pixels.reshape(-1, 3) // 8, axis=0)
    assert len(colours) > 50, f"the canvas shows only {len(colours)} colours"
    # ... and the scene holds the table, the frames and the reproduction.
    trajectory = tab.trajectory()
    assert trajectory.shape == (200, 3) and np.ptp(trajectory[:, :2], axis=0).min() > 0.1

    # The frames panel: one folder per movable frame with its observed box and pose fields.
    frames = tab.folder("Frames")
    for name in FRAMES:
        folder = tab.folder(name)
        assert folder.is_visible()
        assert tab.checkbox(name, "observed").is_checked()
        x, y, yaw = tab.frame_pose(name)
        assert float(tab.number(name, "x [m]")) == pytest.approx(x, abs=1e-3)
        assert float(tab.number(name, "y [m]")) == pytest.approx(y, abs=1e-3)
        assert float(tab.number(name, "yaw [deg]")) == pytest.approx(np.degrees(yaw), abs=0.02)
    assert frames.is_visible()

    # The model panel with its settings, Refit and the fit readout.
    model = tab.folder("Model")
    assert tab.number("Model", "K") == str(dust.TASK.default_n_components)
    assert tab.field("Model", "reg").is_visible()  # a typed field (its label is not a <label for>)
    for label in ("E-step", "fusion", "covariance"):
        assert model.get_by_label(label, exact=True).is_visible(), label
    assert model.get_by_role("button", name="Refit").is_enabled()
    assert model.get_by_text(f"K = {dust.TASK.default_n_components},").is_visible()

    # Both plots, drawn with their data, a legend line per frame, scrolled into view.
    tab.folder("Plots")
    importance = tab.plot(IMPORTANCE_TITLE)
    precision = tab.plot(PRECISION_TITLE)
    assert importance["labels"] == [
        "t [s]", "robot", "dust_pan", "dust_1", "dust_2",
        "dust_pan not seen", "dust_1 not seen", "dust_2 not seen", "now",  # shading, the time
    ]
    assert precision["labels"][:3] == ["t [s]", "log10 precision", "threshold"]
    for plot in (importance, precision):
        assert plot["width"] > 200 and plot["height"] > 100
        assert len(plot["data"][0]) > 200
    shares = np.stack(importance["data"][1:5])
    np.testing.assert_allclose(shares.sum(axis=0), 1.0, atol=1e-6)
    assert np.isfinite(precision["data"][1]).all()
    legend = page.locator(".uplot", has_text=IMPORTANCE_TITLE).locator(".u-legend")
    legend.scroll_into_view_if_needed()
    for name in ("robot", *FRAMES):
        assert legend.get_by_text(name, exact=True).is_visible()
    # A live legend: the values under the cursor when hovering ("--" until then).
    assert page.locator(".u-title", has_text=PRECISION_TITLE).is_visible()
    assert not tab.console_errors, tab.console_errors
    assert not tab.page_errors, tab.page_errors


def test_refused_input_shows_why_and_the_page_keeps_working(tab: WorkbenchPage) -> None:
    before = tab.frame_pose("dust_1")
    trajectory = tab.trajectory()

    tab.set_number("dust_1", "x [m]", 5)  # off the table
    wait_until(lambda: "refused" in tab.status(), "the refusal in the status line")
    status = tab.status()
    assert "dust_1 x must be 0.15 to 1 m; 5 is out of range" in status, status
    notes = wait_until(lambda: [n for n in tab.notifications() if "Refused" in n], "a notification")
    assert "out of range" in notes[0]
    # Nothing changed: the field keeps what was typed (to fix it), the gizmo and trajectory stayed.
    assert tab.number("dust_1", "x [m]") == "5"
    assert tab.frame_pose("dust_1") == pytest.approx(before)
    np.testing.assert_array_equal(tab.trajectory(), trajectory)
    assert not [e for e in tab.events() if e["name"] == "move_frame"]

    # The page keeps working: a valid value moves the frame.
    tab.set_number("dust_1", "x [m]", 0.5)
    wait_until(lambda: tab.frame_pose("dust_1")[0] == pytest.approx(0.5, abs=1e-6),
               "the gizmo to move to x = 0.5")
    tab.wait_event("move_frame", lambda a: a["name"] == "dust_1" and a["x"] == pytest.approx(0.5))
    assert np.abs(tab.trajectory() - trajectory).max() > 1e-3
    # ... and the accepted action replaces the stale refusal in the status line.
    wait_until(lambda: tab.status() == "Status: Ready.", "the status line to say Ready.")
