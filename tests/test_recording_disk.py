"""Disk trouble mid-session: a sessions folder on a 1 MiB tmpfs that fills up. The workbench goes
on, tells the user ("recording stopped: disk full") and logs one warning line per failure, no
traceback; what was written stays readable.

Needs to mount a tmpfs (root with CAP_SYS_ADMIN); skipped cleanly otherwise.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workbench import recording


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
    for _ in range(20):  # a process that just exited may still hold it for a moment
        subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=30)
        if not os.path.ismount(path):
            break
        time.sleep(0.25)


SCENARIO = """
import json, logging, sys
records = []
class Keep(logging.Handler):
    def emit(self, record):
        records.append({"name": record.name, "level": record.levelno,
                        "traceback": bool(record.exc_info), "message": record.getMessage()})
logging.getLogger().addHandler(Keep())
logging.getLogger().setLevel(logging.INFO)
from workbench import recording
from workbench.commands.serve import recording_hook
from workbench.session import Session
sessions_dir, mode = sys.argv[1], sys.argv[2]
out = {}
if mode == "session":
    session = Session()
    folder = recording.record(session, sessions_dir)
    recorder = recording.recorder_for(folder)
    messages = []
    recorder.set_failure_callback(messages.append)
    for i in range(3000):  # about 100 B of events.jsonl each: more than the disk holds
        session.move_frame("dust_1", x=0.40 + 0.0001 * i, y=0.2)
        if i % 50 == 0:
            session.set_observed("dust_2", i % 100 == 0)  # full outputs: the rrd grows
    recording.stop_recording(folder)  # no footer fits: close still returns
    out.update(folder=str(folder), x=session.poses["dust_1"][0], messages=messages,
               failure=recorder.failure, seqs=[e.seq for e in session.events])
else:  # a real viser server and websocket client, as `workbench serve` runs them
    import viser
    from workbench.server import WorkbenchApp, geometry
    from workbench.server.wsclient import ViserWebsocketClient
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = WorkbenchApp(server, Session, on_session=recording_hook(sessions_dir), background=False)
    client = ViserWebsocketClient(server.get_port())
    (view,) = app.wait_for_views(1)
    recorder = recording.recorder_for(view.session)
    i = 0
    while recorder.failure != "recording stopped: disk full" and i < 5000:
        view.handle_drag("dust_1", (0.40 + 0.0001 * i, 0.2, 0.0), geometry.yaw_to_wxyz(0.4))
        if i % 20 == 0:  # full outputs: the rrd grows
            view.session.set_observed("dust_2", i % 40 == 0)
        i += 1
    for k in range(20):  # the session goes on
        view.handle_drag("dust_1", (0.60, 0.1 + 0.01 * k, 0.0), geometry.yaw_to_wxyz(0.4))
    def notified():
        return any(m["props"]["body"] == "recording stopped: disk full"
                   for m in client.messages("NotificationShowMessage"))
    out.update(notified=client.wait_for(notified, timeout=30), status=view.status_message,
               pose=list(view.session.poses["dust_1"][:2]), failure=recorder.failure)
    client.close()
    app.close()
    server.stop()
out["records"] = records
print(json.dumps(out), flush=True)
"""


def _run(sessions_dir: Path, mode: str) -> dict:
    """Run a scenario in its own process (a hang at a broken file fails here, bounded)."""
    done = subprocess.run([sys.executable, "-c", SCENARIO, str(sessions_dir), mode],
                          capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def _problems(records: list[dict]) -> list[dict]:
    """Records with a traceback, or errors, from the workbench's loggers."""
    return [r for r in records if r["name"].startswith("workbench")
            and (r["traceback"] or r["level"] >= logging.ERROR)]


def test_a_full_disk_stops_the_recording_not_the_session(small_disk):
    out = _run(small_disk / "sessions", "session")
    assert out["x"] == pytest.approx(0.40 + 0.0001 * 2999)
    messages = out["messages"]
    assert messages[-1] == "recording stopped: disk full" and out["failure"] == messages[-1]
    assert len(messages) <= 2  # once for the rrd (if it failed first), once for the events
    warnings = [r for r in out["records"] if "recording stopped" in r["message"]]
    assert len(warnings) == len(messages) and not _problems(out["records"])
    log = recording.read_events(out["folder"])  # what was written stays readable (torn line)
    written = [e["seq"] for _, e in log.events]
    assert 0 < len(written) < len(out["seqs"])
    assert written == out["seqs"][: len(written)]
    assert not log.complete


def test_the_workbench_tells_the_user_and_keeps_serving(small_disk):
    """The status line and a notification say it; dragging goes on."""
    out = _run(small_disk / "sessions", "server")
    assert out["failure"] == "recording stopped: disk full"
    assert out["pose"] == pytest.approx([0.60, 0.29])
    assert out["notified"] and "recording stopped: disk full" in out["status"]
    assert not _problems(out["records"])


@pytest.mark.parametrize(
    "error, message",
    [
        (OSError(28, "No space left on device"), "recording stopped: disk full"),
        (OSError(30, "Read-only file system"), "recording stopped: the sessions folder is not writable"),
        (PermissionError(13, "Permission denied"),
         "recording stopped: the sessions folder is not writable"),
        (OSError(27, "File too large"), "recording stopped: file size limit reached"),
    ],
)
def test_what_the_user_is_told_for_each_kind_of_disk_trouble(error, message, tmp_path):
    """(A read-only folder cannot be made here: root ignores permissions and a tmpfs with open
    files cannot be remounted read-only; the message for it is checked from its errno.)"""
    from workbench.recording.recorder import failure_message

    assert failure_message(error, tmp_path) == message
