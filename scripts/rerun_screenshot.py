"""Open a recorded ``session.rrd`` in rerun's web viewer (``rerun --web-viewer``, shipped with
rerun-sdk) in headless Chromium and save a screenshot (default ``docs/rerun-session.png``).

Without ``--rrd``, records a short scripted session first (dust_1 dragged for 1.5 s, dust_2
hidden, the time slider at 4 s), in a temporary folder. Needs Playwright for Python and Chromium
(``apt-get install chromium``); see tests/browser.

    .venv/bin/python scripts/rerun_screenshot.py [--rrd sessions/<folder>/session.rrd]
        [--out docs/rerun-session.png] [--settle 20]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "browser"))

from browser_driver import launch_chromium, require_playwright  # noqa: E402

VIEWPORT = {"width": 1600, "height": 900}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def record_demo_session(sessions_dir: Path) -> Path:
    """A short scripted session recorded live; returns its ``session.rrd``."""
    from workbench import recording
    from workbench.session import Session

    session = Session()
    folder = recording.record(session, sessions_dir)
    for i in range(30):  # a drag at 20 Hz
        session.move_frame("dust_1", x=0.50 + 0.003 * i, y=0.18 + 0.002 * i, yaw=0.5)
        time.sleep(0.05)
    time.sleep(0.5)  # the drag ends: its full outputs are logged
    session.set_observed("dust_2", False)
    session.set_time(4.0)
    recording.stop_recording(folder)
    return folder / recording.RRD_FILE


@contextlib.contextmanager
def web_viewer(rrd: Path) -> Iterator[str]:
    """``rerun RRD --web-viewer`` on 127.0.0.1 and free ports; yields the viewer's URL."""
    web, grpc = free_port(), free_port()
    env = {**os.environ, "BROWSER": "true"}  # rerun must not try to open a browser itself
    proc = subprocess.Popen(  # noqa: S603 - our own interpreter and file
        [sys.executable, "-m", "rerun", str(rrd), "--web-viewer", "--bind", "127.0.0.1",
         "--web-viewer-port", str(web), "--port", str(grpc), "--renderer", "webgl",
         "--hide-welcome-screen"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", web), 1):
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"rerun --web-viewer did not start (exit code {proc.poll()})")
            time.sleep(0.2)
        yield (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
               "&renderer=webgl")
    finally:  # `python -m rerun` runs the viewer binary as a child: stop its whole group
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def screenshot(rrd: Path, out: Path, settle: float = 20.0, browser: Any = None,
               drawn: Callable[[Path], bool] | None = None, timeout: float = 120.0) -> Path:
    """Open ``rrd`` in the web viewer, let it load and render for ``settle`` s, save ``out``.

    ``browser``: a running Playwright Chromium to use (a test's); None starts one (Playwright's
    sync API allows one running instance per thread). ``drawn``: given, the screenshot is taken
    again every two seconds after ``settle`` until ``drawn(out)`` holds or ``timeout`` s have
    passed (a loaded machine's software WebGL may take longer than any fixed wait).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    with web_viewer(rrd) as url:
        if browser is not None:
            _shoot(browser, url, out, settle, drawn, timeout)
            return out
        sync_playwright = require_playwright()
        with sync_playwright() as playwright:
            own = launch_chromium(playwright)
            try:
                _shoot(own, url, out, settle, drawn, timeout)
            finally:
                own.close()
    return out


def _shoot(browser: Any, url: str, out: Path, settle: float,
           drawn: Callable[[Path], bool] | None = None, timeout: float = 120.0) -> None:
    page = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(url, wait_until="load", timeout=120_000)
        page.wait_for_selector("canvas", timeout=120_000)
        # The viewer is one canvas drawn by wasm: nothing on the page says "loaded", so give it
        # time to stream the recording and draw it (software WebGL is slow).
        page.wait_for_timeout(settle * 1000)
        deadline = time.monotonic() + timeout
        page.screenshot(path=str(out))
        while drawn is not None and not drawn(out) and time.monotonic() < deadline:
            page.wait_for_timeout(2000)
            page.screenshot(path=str(out))
    finally:
        page.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rrd", type=Path, default=None, help="recording to show")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "rerun-session.png")
    parser.add_argument("--settle", type=float, default=20.0,
                        help="seconds the viewer gets to load and draw (default %(default)s)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rrd = args.rrd if args.rrd is not None else record_demo_session(Path(tmp) / "sessions")
        if not rrd.is_file():
            raise SystemExit(f"no recording at {rrd}")
        print(f"wrote {screenshot(rrd, args.out, args.settle)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
