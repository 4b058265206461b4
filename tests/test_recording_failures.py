"""The recording when its disk or its rerun side misbehave: a slow fsync never holds up an event
write, and a failing session.rrd never stops events.jsonl nor hangs the session or close()."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from workbench import io, recording
from workbench.io import save_dataset
from workbench.recording import events
from workbench.tasks.dust import generate_dataset

DEADLINE = 120.0
"""Seconds after which a blocked call counts as hung (a guard, not a timing measurement)."""


def test_event_writes_do_not_wait_for_an_fsync_in_flight(tmp_path, monkeypatch):
    in_fsync, disk_done = threading.Event(), threading.Event()
    real_fsync = os.fsync

    def slow_disk_fsync(fd: int) -> None:
        if threading.current_thread().name == "events-fsync":
            in_fsync.set()
            disk_done.wait()  # a disk that syncs for as long as this test wants
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", slow_disk_fsync)
    log = events.EventFile(tmp_path / "events.jsonl")
    try:
        log.write({"n": 0})
        assert in_fsync.wait(DEADLINE), "the background fsync did not start"
        written = threading.Event()

        def writer() -> None:
            for n in range(1, 50):
                log.write({"n": n})
            written.set()

        threading.Thread(target=writer, daemon=True).start()
        finished = written.wait(DEADLINE)
    finally:
        disk_done.set()
    assert finished, "an event write waited for the background fsync (the writer lock was held)"
    log.close()
    lines = (tmp_path / "events.jsonl").read_text().splitlines()
    assert [json.loads(line)["n"] for line in lines] == list(range(50))
    with pytest.raises(ValueError, match="is closed"):
        log.write({"n": 50})
    log.close()  # idempotent


def test_one_json_converter_and_it_is_strict():
    assert events.to_json is io.to_json
    assert not (Path(recording.__file__).parent / "jsonable.py").exists()
    assert events.dumps({"x": (1, 2.5)}) == b'{"x":[1,2.5]}\n'
    for bad in (float("nan"), float("inf"), object()):
        with pytest.raises(ValueError, match="cannot store"):
            events.dumps({"x": bad})


FAILING_RRD = """
import json, resource, signal, sys
from workbench.recording import MAX_BACKLOG, record, recorder_for, rerun_log
from workbench.session import Session

rerun_log.RRD_FLUSH_INTERVAL = 0.0  # every batch flush waits for the file: the failure shows at once
session = Session(dataset=sys.argv[1])
# The disk quota of session.rrd: a write past it fails (EFBIG) and rerun's file writer stops.
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[3]), int(sys.argv[3])))
folder = record(session, sys.argv[2], full_interval=0.0)  # every event in full: the rrd grows fast
recorder = recorder_for(folder)
print(folder, flush=True)
i = 0
while recorder.rrd_error is None:  # a user dragging until session.rrd hits the limit
    session.move_frame("dust_1", x=0.40 + 0.002 * (i % 100), y=-0.05)
    i += 1
    if i > 20000:
        sys.exit("session.rrd never failed")
failed_at = len(session.events)
for k in range(2 * MAX_BACKLOG + 10):  # more than the backlog: nothing may block any more
    session.move_frame("dust_2", x=0.70 + 0.001 * (k % 50), y=0.0)
recorder.wait()
recorder.close()
print(json.dumps({"events": len(session.events), "failed_at": failed_at,
                  "error": repr(recorder.rrd_error)}), flush=True)
"""


def test_a_failing_rrd_keeps_events_jsonl_going_and_close_returns(tmp_path):
    dataset = save_dataset(tmp_path / "dust.npz", generate_dataset(6, seed=5))
    limit = 400_000  # bytes: the rrd passes it after a few dozen events, events.jsonl never does
    proc = subprocess.run(
        [sys.executable, "-c", FAILING_RRD, str(dataset), str(tmp_path / "sessions"), str(limit)],
        capture_output=True,
        text=True,
        timeout=DEADLINE * 3,  # a hang (a full queue, a dead worker) fails here
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    folder, result = Path(lines[0]), json.loads(lines[-1])
    # rerun reports the dead writer as its own error or as a flush that timed out (which comes
    # first depends on its threads); either way the rrd stopped and was reported
    assert any(text in result["error"] for text in ("File-writer", "rerun", "Flush timed out")), result
    assert result["events"] > result["failed_at"] + 2 * recording.MAX_BACKLOG
    log = recording.read_events(folder)
    assert log.complete and log.torn_line is None
    assert [e["seq"] for _, e in log.events] == list(range(result["events"]))
    assert log.footer["n_events"] == result["events"] and log.footer["rrd_error"] == result["error"]
    assert (folder / "session.rrd").stat().st_size <= limit
    (info,) = recording.list_sessions(folder.parent)
    assert info.complete and info.n_events == result["events"]
