"""A disk about to fill up is said at once (#29 item 11): the rerun recording stops while a reserve
is still free, the user is told "rerun recording stopped: disk full", and events.jsonl goes on."""

from __future__ import annotations

import shutil
from collections import namedtuple

from workbench import recording
from workbench.recording import recorder as recorder_module
from workbench.session import Session

Usage = namedtuple("Usage", "total used free")


def test_the_rrd_stops_with_a_reserve_left_and_the_events_go_on(tmp_path, monkeypatch):
    session = Session()
    folder = recording.record(session, tmp_path)
    rec = recording.recorder_for(folder)
    messages: list[tuple[str, int]] = []
    rec.set_failure_callback(lambda message: messages.append((message, len(session.events))))
    session.move_frame("dust_1", x=0.45, y=0.2)
    rec.wait()
    assert messages == []
    real = shutil.disk_usage
    monkeypatch.setattr(recorder_module.shutil, "disk_usage",
                        lambda path: Usage(10**9, 10**9 - 1000, recorder_module.DISK_RESERVE - 1)
                        if str(path).startswith(str(tmp_path)) else real(path))
    session.set_observed("dust_2", False)  # the next batch finds the disk all but full
    rec.wait()
    ((message, n_events),) = messages
    assert message.startswith("rerun recording stopped: disk full (events.jsonl goes on") and n_events == 2
    monkeypatch.undo()
    session.set_observed("dust_2", True)
    recording.stop_recording(folder)
    log = recording.read_events(folder)
    assert [e["name"] for _, e in log.events] == ["move_frame", "set_observed", "set_observed"]
    assert "No space left on device" in str(log.footer.get("rrd_error"))
