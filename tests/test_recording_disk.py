"""Disk trouble mid-session: a sessions folder on a 1 MiB tmpfs that fills up. The workbench goes
on, tells the user ("recording stopped: disk full") and logs one warning line per failure, no
traceback; what was written stays readable.

Needs to mount a tmpfs (root with CAP_SYS_ADMIN); skipped cleanly otherwise.
"""

from __future__ import annotations

import logging
import subprocess
from pathlib import Path

import pytest
import viser

from workbench import recording
from workbench.commands.serve import recording_hook
from workbench.server import WorkbenchApp, geometry
from workbench.server.wsclient import ViserWebsocketClient
from workbench.session import Session


def _mount(path: Path, size: str) -> None:
    path.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                              capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as error:
        pytest.skip(f"cannot mount a tmpfs here: {error}")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs, unmounted at the end."""
    path = tmp_path / "small"
    _mount(path, "1m")
    yield path
    subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=30)


def _problems(caplog) -> list[logging.LogRecord]:
    """Records with a traceback, or errors, from the workbench's loggers."""
    return [r for r in caplog.records if r.name.startswith("workbench")
            and (r.exc_info or r.levelno >= logging.ERROR)]


def test_a_full_disk_stops_the_recording_not_the_session(small_disk, caplog):
    caplog.set_level(logging.INFO)
    session = Session()
    folder = recording.record(session, small_disk / "sessions")
    recorder = recording.recorder_for(folder)
    messages = []
    recorder.set_failure_callback(messages.append)
    for i in range(3000):  # about 100 B of events.jsonl each: more than the disk holds with the rrd
        session.move_frame("dust_1", x=0.40 + 0.0001 * i, y=0.2)
        if i % 50 == 0:
            session.set_observed("dust_2", i % 100 == 0)  # full outputs: the rrd grows
    assert session.poses["dust_1"][0] == pytest.approx(0.40 + 0.0001 * 2999)
    recording.stop_recording(folder)  # no footer fits: close still returns
    assert messages[-1] == "recording stopped: disk full" and recorder.failure == messages[-1]
    assert len(messages) <= 2  # once for the rrd (if it failed first), once for the events
    warnings = [r for r in caplog.records if "recording stopped" in r.getMessage()]
    assert len(warnings) == len(messages) and not _problems(caplog)
    log = recording.read_events(folder)  # what was written stays readable (a torn last line)
    written = [e["seq"] for _, e in log.events]
    assert 0 < len(written) < len(session.events)
    assert written == [e.seq for e in session.events[: len(written)]]
    assert not log.complete


def test_the_workbench_tells_the_user_and_keeps_serving(small_disk, caplog):
    """A real viser server and websocket client: the status line and a notification say it."""
    caplog.set_level(logging.INFO)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = WorkbenchApp(server, Session, on_session=recording_hook(str(small_disk / "sessions")),
                       background=False)
    client = ViserWebsocketClient(server.get_port())
    try:
        (view,) = app.wait_for_views(1)
        recorder = recording.recorder_for(view.session)
        i = 0
        while recorder.failure != "recording stopped: disk full":
            assert i < 5000, "the 1 MiB disk never filled up"
            view.handle_drag("dust_1", (0.40 + 0.0001 * i, 0.2, 0.0), geometry.yaw_to_wxyz(0.4))
            if i % 20 == 0:  # full outputs: the rrd grows
                view.session.set_observed("dust_2", i % 40 == 0)
            i += 1
        for k in range(20):  # the session goes on
            view.handle_drag("dust_1", (0.60, 0.1 + 0.01 * k, 0.0), geometry.yaw_to_wxyz(0.4))
        assert view.session.poses["dust_1"][:2] == pytest.approx((0.60, 0.29))

        def notified() -> bool:
            return any(m["props"]["body"] == "recording stopped: disk full"
                       for m in client.messages("NotificationShowMessage"))

        assert client.wait_for(notified, timeout=30), client.messages("NotificationShowMessage")
        assert "recording stopped: disk full" in view.status_message
        assert not _problems(caplog)
    finally:
        client.close()
        app.close()
        server.stop()
