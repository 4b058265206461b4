"""The ``events.jsonl`` format piece by piece: the JSON lines, the header, event and footer lines,
the append-only writer and every refusal of the reader (each naming its line)."""

from __future__ import annotations

import json
import os
import stat
import threading
import time
from pathlib import Path

import pytest

from workbench import __version__, io
from workbench.recording import events
from workbench.recording.provenance import demoset_sha256, file_sha256
from workbench.session import OPERATIONS, Event, Session


@pytest.fixture(scope="module")
def session() -> Session:
    s = Session()
    s.move_frame("dust_1", x=0.6)
    s.set_observation_window("dust_pan", 1.0, 9.0)
    return s


# -- lines -------------------------------------------------------------------------------------


def test_dumps_is_one_compact_strict_json_line():
    assert events.dumps({"a": 1, "b": [1.5, "x"], "c": None}) == b'{"a":1,"b":[1.5,"x"],"c":null}\n'
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError):
            events.dumps({"t": bad})


def test_header_holds_what_replay_needs(session):
    started = 86400.25  # 1970-01-02T00:00:00.250 UTC
    line = events.header(session, "abc123", started, "session.rrd")
    assert line["kind"] == "header" and line["format"] == "tpgmm-workbench-session"
    assert line["format_version"] == events.FORMAT_VERSION == 1
    assert line["package"] == "tpgmm-workbench" and line["package_version"] == __version__
    assert line["session_id"] == "abc123" and line["started"] == started
    assert line["started_utc"] == "1970-01-02T00:00:00.250+00:00"
    assert line["dataset"] == {"path": None, "sha256": None, "data_sha256": demoset_sha256(session.demoset)}
    assert line["settings"] == session.settings
    assert line["prior_events"] == len(session.events) == 2
    assert line["rrd"] == "session.rrd"
    state = line["initial_state"]
    assert state == {
        "poses": {name: list(pose) for name, pose in session.poses.items()},
        "observed": session.observed,
        "windows": {name: list(window) for name, window in session.windows.items()},
        "time": session.time,
        "confidence_threshold": session.confidence_threshold,
        "demonstrations": [{"dataset": m} for m in range(session.demoset.n_demos)],
        "remember": {name: False for name in session.movable_frames},
        "fill_gaps": False,
        "novelty_gate": False,
        "threshold_set_by_user": False,
    }
    assert state["windows"]["dust_pan"] == [1.0, 9.0]
    json.loads(events.dumps(line))  # a valid JSON line


def test_event_line_adds_the_loaded_files_hashes(tmp_path):
    s = Session()
    path = io.save_dataset(tmp_path / "same.npz", io.load_dataset())
    s.load_demonstrations(path)
    line = events.event_line(s.events[-1], s)
    assert line["name"] == "load_demonstrations" and line["args"] == {"path": str(path)}
    assert line["dataset"] == {
        "path": str(path.resolve()),
        "sha256": file_sha256(path),
        "sidecar_sha256": file_sha256(path.with_suffix(".json")),
        "data_sha256": demoset_sha256(s.demoset),
    }
    other = events.event_line(Event(7, 12.5, "set_time", {"t": 1.0}), s)
    assert other == {"seq": 7, "time": 12.5, "name": "set_time", "args": {"t": 1.0}}


def test_footer_counts_the_events_and_names_a_rerun_failure():
    before = time.time()
    line = events.footer(3, 2)
    assert before <= line["closed"] <= time.time()
    assert line == {"kind": "footer", "closed": line["closed"], "n_events": 3, "last_seq": 2}
    failed = events.footer(0, None, RuntimeError("disk full"))
    assert failed["rrd_error"] == "RuntimeError('disk full')" and failed["last_seq"] is None


# -- writer ------------------------------------------------------------------------------------


def test_event_file_appends_lines_and_refuses_to_reuse_a_file(tmp_path):
    path = tmp_path / "events.jsonl"
    log = events.EventFile(path)
    assert log.path == path
    log.write({"a": 1})
    log.write({"b": 2})
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644 & ~umask
    log.close()
    log.close()  # idempotent
    assert path.read_bytes() == b'{"a":1}\n{"b":2}\n'
    with pytest.raises(ValueError, match=r"events.jsonl is closed; start a new recording"):
        log.write({"c": 3})
    with pytest.raises(FileExistsError):
        events.EventFile(path)  # never appends to (or truncates) an existing session's log


def test_event_file_fsyncs_in_the_background_and_records_a_failure(tmp_path, monkeypatch):
    synced: list[int] = []
    calls = threading.Semaphore(0)
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        synced.append(fd)
        calls.release()
        if len(synced) == 2:
            raise OSError(28, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    log = events.EventFile(tmp_path / "events.jsonl")
    threads = [t for t in threading.enumerate() if t.name == "events-fsync"]
    assert threads and all(t.daemon for t in threads)  # never blocks interpreter exit
    log.write({"a": 1})
    assert calls.acquire(timeout=10), "the background thread never fsynced"
    assert log.fsync_error is None
    log.write({"b": 2})
    assert calls.acquire(timeout=10), "the background thread fsyncs only once"
    deadline = time.monotonic() + 10
    while log.fsync_error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert isinstance(log.fsync_error, OSError) and log.fsync_error.errno == 28
    log.write({"c": 3})  # the writes go on
    log.close()
    assert (tmp_path / "events.jsonl").read_bytes().count(b"\n") == 3


# -- reader ------------------------------------------------------------------------------------


def _header() -> dict:
    return {"kind": "header", "format": events.FORMAT, "format_version": 1, "started": 1.0}


def _write(folder: Path, *lines, newline: bool = True) -> Path:
    text = "\n".join(x if isinstance(x, str) else json.dumps(x) for x in lines)
    (folder / "events.jsonl").write_text(text + ("\n" if newline else ""))
    return folder


def _event(seq, name="reset", **extra) -> dict:
    return {"seq": seq, "time": 2.0, "name": name, "args": {}, **extra}


def test_read_events_parses_header_events_and_footer(tmp_path):
    footer = {"kind": "footer", "closed": 3.0, "n_events": 2, "last_seq": 5}
    log = events.read_events(_write(tmp_path, _header(), _event(0), _event(5), footer))
    assert log.header == _header() and log.footer == footer and log.complete
    assert log.events == ((2, _event(0)), (3, _event(5)))
    assert log.torn_line is None and log.path == tmp_path / "events.jsonl"


def test_a_torn_first_event_is_tolerated(tmp_path):
    log = events.read_events(_write(tmp_path, _header(), '{"seq": 0, "ti', newline=False))
    assert log.torn_line == 2 and log.events == () and not log.complete


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        ([], r"events.jsonl is empty: the session has no header line"),
        (['{"kind": "header", "format": "x'], r"line 1 is corrupt .*up to line 0"),
        ([_header(), "[1, 2]", _event(1)], r"line 2 is corrupt \(not a JSON object\).*up to line 1 \(copy"),
        ([{**_header(), "kind": "event"}], r"line 1 is not a tpgmm-workbench-session header"),
        ([{**_header(), "format": "other"}], r"line 1 is not a tpgmm-workbench-session header"),
        ([{**_header(), "format_version": 2}],
         r"line 1: format version 2 is not supported \(this workbench reads version 1\)"),
        ([{**_header(), "started": "noon"}],
         r"events.jsonl line 1: the header's 'started' must be a finite number"),
        ([_header(), {"kind": "footer", "closed": 1.0}, _event(0)], r"line 3: data after the footer line"),
        ([_header(), {"kind": "footer"}],
         r"events.jsonl line 2: the footer's 'closed' must be a finite number"),
        ([_header(), {"seq": 0, "time": 1.0, "name": "reset"}], r"line 2: event lacks \['args'\]"),
        ([_header(), {"seq": 0}], r"line 2: event lacks \['args', 'name', 'time'\]"),
        ([_header(), _event("0")], r"line 2: seq must be an integer, name a string and args an object"),
        ([_header(), _event(True)], r"line 2: seq must be an integer"),
        ([_header(), {**_event(0), "args": []}], r"line 2: seq must be an integer"),
        ([_header(), {**_event(0), "name": 3}], r"line 2: seq must be an integer"),
        ([_header(), _event(0), _event(0)], r"line 3: seq 0 does not follow 0"),
        ([_header(), _event(0, name="teleport")],
         r"line 2: unknown event name 'teleport' \(known: " + ", ".join(OPERATIONS) + r"\)"),
    ],
)
def test_read_events_refuses_bad_files_naming_the_line(tmp_path, lines, message):
    _write(tmp_path, *lines, newline=bool(lines))
    with pytest.raises(ValueError, match=message):
        events.read_events(tmp_path)


def test_a_torn_header_is_not_tolerated(tmp_path):
    _write(tmp_path, '{"kind": "header", "form', newline=False)
    with pytest.raises(ValueError, match=r"events.jsonl line 1 is corrupt"):
        events.read_events(tmp_path)


def test_read_events_names_a_missing_file_and_may_skip_the_name_check(tmp_path):
    with pytest.raises(ValueError, match=r"events.jsonl does not exist; is .* a session folder\?"):
        events.read_events(tmp_path)
    log = events.read_events(_write(tmp_path, _header(), _event(0, name="teleport")), check_names=False)
    assert log.events[0][1]["name"] == "teleport"
