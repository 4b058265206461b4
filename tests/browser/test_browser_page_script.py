"""The page script in real Chromium (#29): Space plays and pauses, Ctrl+Z undoes (not while typing
in a field), a stopped server is said in words, the plot legends show no ``name: --`` rows, and
no tooltip covers the Playback buttons."""

from __future__ import annotations

import pytest
from browser_driver import ACTION_TIMEOUT, VIEWPORT, WorkbenchPage, WorkbenchServer, wait_until

from workbench.server.page_script import STOPPED_MESSAGE

pytestmark = pytest.mark.browser

PLAYBACK_BUTTONS = ("Play", "Undo", "Reset frames", "Reset all", "Reset view")


def _leave_the_field(tab: WorkbenchPage) -> None:
    """Click an empty part of the control panel (what a person does before a shortcut)."""
    tab.folder("Playback").locator("xpath=./div[1]").hover()
    tab.page.evaluate("document.activeElement && document.activeElement.blur()")


def test_space_plays_and_pauses_and_ctrl_z_undoes_the_last_change(tab: WorkbenchPage) -> None:
    tab.page.keyboard.press("Space")
    tab.wait_event("play")
    wait_until(lambda: tab.folder("Playback").get_by_role("button", name="Pause").count() == 1,
               "the Play button to become Pause")
    tab.page.keyboard.press("Space")
    tab.wait_event("pause")
    old_x = tab.number("dust_1", "x [m]")
    tab.set_number("dust_1", "x [m]", 0.61)
    tab.wait_event("move_frame", lambda a: a["name"] == "dust_1" and a["x"] == 0.61)
    # In a text field, Ctrl+Z and Space are the field's own: no undo, no play.
    field = tab.field("dust_1", "x [m]")
    field.focus()
    tab.page.keyboard.press("Control+z")
    tab.page.keyboard.press("Space")
    _leave_the_field(tab)
    tab.page.keyboard.press("Control+z")
    tab.wait_event("undo", lambda a: a == {"undoes": "move_frame"})
    wait_until(lambda: tab.number("dust_1", "x [m]") == old_x,
               "the x field to show the pose before the move")
    names = [e["name"] for e in tab.events()]
    assert names.count("play") == 1 and names.count("pause") == 1 and names.count("undo") == 1
    assert "Undone: the frame's move." in tab.status()


def test_the_undo_button_takes_back_a_hidden_frame(tab: WorkbenchPage) -> None:
    box = tab.checkbox("dust_2", "observed")
    box.uncheck()
    tab.wait_event("set_observed", lambda a: a == {"name": "dust_2", "flag": False})
    tab.click("Playback", "Undo")
    tab.wait_event("undo", lambda a: a == {"undoes": "set_observed"})
    wait_until(box.is_checked, "the observed box to be ticked again")
    button = tab.folder("Playback").get_by_role("button", name="Undo")
    wait_until(button.is_disabled, "Undo to be disabled with nothing left to undo")


def _overlap(a: dict, b: dict) -> bool:
    return (min(a["x"] + a["width"], b["x"] + b["width"]) > max(a["x"], b["x"])
            and min(a["y"] + a["height"], b["y"] + b["height"]) > max(a["y"], b["y"]))


def test_no_tooltip_covers_the_playback_buttons(tab: WorkbenchPage) -> None:
    """Hover the Playback buttons and the hinted inputs right below them (the frames' observed
    boxes and windows, dust_pan's folder opened too): no tooltip covers a Playback button."""
    tab.dismiss_notifications()
    tab.folder("dust_pan")  # opened: its inputs sit right below the buttons
    playback = tab.folder("Playback")
    buttons = {name: playback.get_by_role("button", name=name) for name in PLAYBACK_BUTTONS}
    targets = [*buttons.values()]
    for frame in ("dust_pan", "dust_1"):
        targets += [tab.checkbox(frame, "observed"), tab.field(frame, "seen from [s]")]
    tooltips = tab.page.locator("[role=tooltip]")
    seen = 0
    for target in targets:
        target.hover()
        tab.page.wait_for_timeout(900)  # past the tooltips' open delay (500 ms)
        boxes = {name: button.bounding_box() for name, button in buttons.items()}
        for i in range(tooltips.count()):
            tip = tooltips.nth(i).bounding_box()
            if tip is None or not tooltips.nth(i).is_visible():
                continue
            seen += 1
            covered = [name for name, box in boxes.items() if _overlap(tip, box)]
            assert not covered, f"a tooltip covers {covered}"
    assert seen, "no tooltip was shown: the check would see none"


_LEGEND_JS = """(i) => Array.from(document.querySelectorAll('.u-legend.u-live')[i]
    .querySelectorAll('tr.u-series')).map(row => {
      const value = row.querySelector('.u-value');
      return [row.querySelector('.u-label').textContent, value.textContent,
              getComputedStyle(value).visibility, getComputedStyle(row).visibility];
    })"""


def test_plot_legends_show_values_under_the_cursor_and_no_dashes_elsewhere(tab: WorkbenchPage) -> None:
    tab.dismiss_notifications()
    plot = tab.page.locator(".uplot").first
    plot.scroll_into_view_if_needed()
    n = tab.page.evaluate("document.querySelectorAll('.u-legend.u-live').length")
    assert n >= 2  # importance and precision
    for i in range(n):
        for label, value, shown, _row in tab.page.evaluate(_LEGEND_JS, i):
            assert shown == "hidden" or value != "--", f"legend {i}: '{label}: {value}' shown"
    rows = tab.page.evaluate(_LEGEND_JS, 0)
    assert rows[0][3] == "hidden"  # the x row ("t [s]") waits for the cursor too
    assert [r[0] for r in rows[1:4]] == ["robot", "dust_pan", "dust_1"]
    over = plot.locator(".u-over").bounding_box()
    tab.page.mouse.move(over["x"] + 0.3 * over["width"], over["y"] + 0.5 * over["height"])
    wait_until(lambda: tab.page.evaluate(_LEGEND_JS, 0)[1][1] != "--", "values under the cursor")
    for label, value, shown, row in tab.page.evaluate(_LEGEND_JS, 0):
        assert shown == "visible" and row == "visible", label
        float(value)  # a number: t, each importance, each band, the marker
    tab.page.mouse.move(2, 2)  # away: back to names only
    wait_until(lambda: tab.page.evaluate(_LEGEND_JS, 0)[1][2] == "hidden", "the values to hide")


def test_a_stopped_server_is_said_in_words(browser, tmp_path) -> None:
    server = WorkbenchServer(tmp_path / "sessions", ["--resume-grace", "0"]).start()
    context = browser.new_context(viewport=VIEWPORT)
    context.set_default_timeout(ACTION_TIMEOUT * 1000)
    try:
        tab = WorkbenchPage(context.new_page(), server).open()
        banner = tab.page.locator("#workbench-stopped")
        assert banner.count() == 0
        assert server.stop() == 0
        banner.wait_for(state="visible", timeout=30_000)
        assert banner.inner_text() == STOPPED_MESSAGE.replace("`", "")
        assert "workbench serve" in banner.inner_text() and "reload" in banner.inner_text()
    finally:
        context.close()
        server.stop()
