"""Screenshots of the real workbench page for the README (headless Debian Chromium).

Starts ``workbench serve`` on a free loopback port (sessions recorded into a temporary folder),
opens the page like a person would, and saves

* ``docs/workbench.png``: the workbench as it opens (scene, frames and model panels), seen from
  the server's initial camera (``--zoom N`` scrolls the wheel N times over the table first);
* ``docs/workbench-hidden-frame.png``: the same with dust 1 not observed (unticked), the gate
  threshold at 12: the faint "every frame seen" path beside the reproduction, the gated steps in
  red on it, the precision plot and the gate readout naming the interval in view.
* ``docs/teach.png``: pbdlib's ``Data02.mat`` served (``--data02``, default
  ``../shared/data/pbdlib/Data02.mat`` beside the repo) with a take in progress: Record pressed
  and the tool's gizmo dragged with the mouse, the take's path drawn over the reproduction.

Usage::

    .venv/bin/python scripts/screenshots.py [--out docs] [--width 1600] [--height 1100] [--zoom 0]
        [--data02 PATH]

Needs Playwright for Python and Chromium (``apt-get install chromium``); see tests/browser.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "browser"))

from browser_driver import (  # noqa: E402
    IMPORTANCE_TITLE,
    WorkbenchPage,
    WorkbenchServer,
    launch_chromium,
    require_playwright,
)


def zoom_in(tab: WorkbenchPage, clicks: int = 2) -> None:
    """Scroll the mouse wheel over the table, as a person zooming in would."""
    box = tab.page.evaluate(
        "() => { const r = window.__viserMutable.canvas.getBoundingClientRect();"
        " return [r.x, r.y, r.width, r.height]; }"
    )
    x, y, width, height = box
    tab.page.mouse.move(x + 0.6 * width, y + 0.55 * height)  # near the pan: it stays in view
    for _ in range(clicks):
        tab.page.mouse.wheel(0, -200)
        tab.page.wait_for_timeout(300)
    tab.page.mouse.move(x + 5, y + height - 5)  # no hover highlight in the picture
    tab.page.wait_for_timeout(1500)


def settle(tab: WorkbenchPage) -> None:
    """Let the scene redraw after the last change (software WebGL is slow)."""
    tab.page.evaluate("() => window.__viserMutable.requestRender()")
    tab.page.wait_for_timeout(2000)


def teach_screenshot(browser: object, data02: Path, out: Path, size: dict) -> Path:
    """``docs/teach.png``: Data02.mat served, a take being recorded by dragging the tool."""
    with tempfile.TemporaryDirectory() as tmp, \
            WorkbenchServer(Path(tmp) / "sessions", [str(data02)]) as server:
        context = browser.new_context(viewport=size, device_scale_factor=1)
        tab = WorkbenchPage(context.new_page(), server).open()
        tab.dismiss_notifications()
        tab.folder("Plots", expand=False).locator("xpath=./div[1]").click()  # fold the plots
        tab.click("Teach", "Record")
        tab.page.wait_for_function(
            "() => { const o = window.__viserMutable.nodeRefFromName['/teach/tool'];"
            " return !!o && o.visible; }"
        )
        # Right first: the frame's label sits above the tool's start and would catch the mouse.
        for axis, pixels in ((0, 130), (1, 140), (0, 150), (1, 110)):
            tab.drag_gizmo_arrow("/teach/tool", axis, pixels, pause_ms=30, steps=8)
        tab.page.mouse.move(5, size["height"] - 5)  # no hover highlight in the picture
        tab.dismiss_notifications()
        tab.folder("Teach").scroll_into_view_if_needed()
        settle(tab)
        path = out / "teach.png"
        tab.page.screenshot(path=str(path))
        context.close()
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(ROOT / "docs"), help="output folder (default docs/)")
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--height", type=int, default=1100)
    parser.add_argument(
        "--zoom", type=int, default=0,
        help="mouse-wheel clicks to zoom in on the table (default 0: the initial camera)",
    )
    parser.add_argument(
        "--data02", default=str(ROOT.parent / "shared" / "data" / "pbdlib" / "Data02.mat"),
        help="pbdlib's Data02.mat for docs/teach.png",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    with tempfile.TemporaryDirectory() as tmp, WorkbenchServer(Path(tmp) / "sessions") as server:
        with require_playwright()() as playwright:
            browser = launch_chromium(playwright)
            context = browser.new_context(
                viewport={"width": args.width, "height": args.height}, device_scale_factor=1
            )
            tab = WorkbenchPage(context.new_page(), server).open()
            tab.dismiss_notifications()
            if args.zoom > 0:
                zoom_in(tab, args.zoom)
            settle(tab)
            first = out / "workbench.png"
            tab.page.screenshot(path=str(first))
            print(f"wrote {first}")

            tab.checkbox("dust_1", "observed").uncheck()
            tab.wait_plot(IMPORTANCE_TITLE, lambda p: p["data"][p["labels"].index("dust_1")].max()
                          == 0.0, "dust_1's importance to drop to 0")
            time_field = tab.folder("Playback").locator("input[inputmode=decimal]").first
            time_field.fill("3.0")
            time_field.press("Enter")
            tab.wait_event("set_time", lambda a: a["t"] == 3.0)
            tab.set_number("Confidence", "gate below log10 precision", 12)
            tab.wait_event("set_confidence_threshold", lambda a: a["log10_value"] == 12.0)
            tab.folder("dust_1", expand=False).locator("xpath=./div[1]").click()  # fold dust_1
            tab.page.locator(".u-title", has_text="log10 precision").scroll_into_view_if_needed()
            # then just far enough for the gate readout below the plot ("Gated 1.6-4.2 s, ...")
            tab.folder("Confidence").get_by_text("Gated", exact=False).first.scroll_into_view_if_needed()
            tab.dismiss_notifications()  # software WebGL's notice may come late
            settle(tab)
            hidden = out / "workbench-hidden-frame.png"
            tab.page.screenshot(path=str(hidden))
            print(f"wrote {hidden}")
            context.close()
            if Path(args.data02).is_file():
                size = {"width": args.width, "height": args.height}
                print(f"wrote {teach_screenshot(browser, Path(args.data02), out, size)}")
            else:
                print(f"no Data02.mat at {args.data02}: docs/teach.png not made (--data02 PATH)")
            browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
