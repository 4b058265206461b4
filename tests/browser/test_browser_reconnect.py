"""A dropped connection does not cost the tab its session: the TCP connection between Chromium and
``workbench serve`` is destroyed from outside (``ss -K``, as a Wi-Fi blip or a proxy timeout
does), viser's client reconnects, and the server hands the tab its own session back."""

from __future__ import annotations

import shutil
import subprocess
from urllib.parse import urlparse

import pytest
from browser_driver import WorkbenchPage, wait_until

pytestmark = pytest.mark.browser


def _drop_connections(port: int) -> None:
    """Destroy every TCP connection to ``port`` on 127.0.0.1 (needs root and a kernel with
    socket destruction, as the machines here have)."""
    done = subprocess.run(["ss", "-K", "dst", "127.0.0.1", "dport", "=", str(port)],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr


@pytest.mark.skipif(shutil.which("ss") is None, reason="needs iproute2's ss")
def test_a_dropped_connection_gets_the_same_session_back(open_tab) -> None:
    tab: WorkbenchPage = open_tab()
    tab.set_number("dust_1", "x [m]", 0.42)
    tab.wait_event("move_frame", lambda args: args["name"] == "dust_1" and args["x"] == 0.42)
    n_folders = len(tab.server.session_folders())
    _drop_connections(urlparse(tab.server.url).port)
    wait_until(lambda: tab.status().startswith("Status: Reconnected"), "the tab to reconnect",
               timeout=60)
    assert float(tab.number("dust_1", "x [m]")) == pytest.approx(0.42)
    assert len(tab.server.session_folders()) == n_folders  # no new session was opened
    tab.set_number("dust_1", "x [m]", 0.45)  # and the same recording goes on
    tab.wait_event("move_frame", lambda args: args["name"] == "dust_1" and args["x"] == 0.45)
