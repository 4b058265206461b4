"""The ``events.jsonl`` format: header, event lines and footer, the append-only writer, the reader.

Line 1 is a header (``"kind": "header"``: format version, package version, dataset path and
sha256, model settings, the state when recording started). Every accepted Session event follows as
one object ``{"seq", "time", "name", "args"}`` (plus the loaded file's ``"dataset"`` hashes for
``load_demonstrations``). A clean close appends a footer (``"kind": "footer"``); a session without
it is *incomplete*.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import json
import math
import os
import threading
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench import __version__
from workbench.io import to_json
from workbench.recording.provenance import session_dataset_record
from workbench.session import OPERATIONS, Event, Session

FORMAT = "tpgmm-workbench-session"
FORMAT_VERSION = 1
EVENTS_FILE = "events.jsonl"
FSYNC_INTERVAL = 0.25
"""Seconds between background fsyncs of ``events.jsonl`` (a SIGKILL loses nothing written)."""


_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"))
"""``json.dumps(..., allow_nan=False, separators=(",", ":"))``'s encoder, made once."""


def dumps(obj: Any) -> bytes:
    """``obj`` as one compact JSON line (UTF-8, trailing newline), via :func:`workbench.io.to_json`.

    Strict: NaN/inf or an unknown type raise ValueError. The recorder never meets one, because the
    Session accepts finite numbers only (poses, windows, time, threshold, settings).
    """
    return (_ENCODER.encode(to_json(obj)) + "\n").encode()


def _utc_iso(unix: float) -> str:
    return _dt.datetime.fromtimestamp(unix, _dt.UTC).isoformat(timespec="milliseconds")


def session_state(session: Session) -> dict:
    """The recorded parts of the state (``Session.recorded_state``: what replay restores before
    the events), as JSON."""
    return to_json(session.recorded_state())


def header(session: Session, session_id: str, started: float, rrd: str | None) -> dict:
    """The first line of ``events.jsonl``."""
    return {
        "kind": "header",
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "package": "tpgmm-workbench",
        "package_version": __version__,
        "session_id": session_id,
        "started": started,
        "started_utc": _utc_iso(started),
        "dataset": session_dataset_record(session),
        "settings": to_json(dict(session.settings)),
        "initial_state": session_state(session),
        "prior_events": len(session.events),
        "rrd": rrd,
    }


def event_line(event: Event, session: Session) -> dict:
    """The ``events.jsonl`` line of an accepted Session ``event`` (after the session applied it)."""
    line: dict[str, Any] = {
        "seq": int(event.seq),
        "time": float(event.time),
        "name": str(event.name),
        "args": to_json(dict(event.args)),
    }
    if event.name == "load_demonstrations":
        line["dataset"] = session_dataset_record(session)
    return line


def footer(n_events: int, last_seq: int | None, rrd_error: BaseException | None = None) -> dict:
    """The last line of a cleanly closed ``events.jsonl`` (closing time is now)."""
    line: dict[str, Any] = {
        "kind": "footer",
        "closed": _time.time(),
        "n_events": n_events,
        "last_seq": last_seq,
    }
    if rrd_error is not None:
        line["rrd_error"] = repr(rrd_error)
    return line


class EventFile:
    """``events.jsonl``: one ``os.write`` per line on an O_APPEND descriptor, background fsync.

    Writers only take the lock around ``os.write`` (a few microseconds). The background thread
    fsyncs a duplicate of the descriptor (``os.dup``, taken under the lock) *outside* the lock, so
    an event written while a slow disk is syncing never waits for it (events are written inside
    ``Session._emit``, with the session's lock held). A line is in the kernel's page cache as soon
    as its ``write`` returns, so a SIGKILL loses at most the line being written; the fsyncs only
    bound what a power loss can take. ``close`` fsyncs and closes the descriptor; an fsync still
    in flight on the duplicate finishes on its own descriptor.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        # Held while recording (released when the process ends, even killed): see is_recording.
        fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._lock = threading.Lock()
        self._dirty = threading.Event()
        self._closed = False
        self.fsync_error: OSError | None = None
        """The last error of a background fsync (the writes go on), or None."""
        self._thread = threading.Thread(target=self._fsync_loop, name="events-fsync", daemon=True)
        self._thread.start()

    def write(self, obj: Any) -> None:
        data = dumps(obj)
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path} is closed; start a new recording")
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view) :]
        self._dirty.set()

    def _fsync_loop(self) -> None:
        while True:
            self._dirty.wait()
            with self._lock:
                if self._closed:
                    return
                self._dirty.clear()
                fd = os.dup(self._fd)  # same open file: fsync-ing it syncs events.jsonl
            try:
                os.fsync(fd)  # outside the lock: writers never wait for the disk
            except OSError as error:  # pragma: no cover - disk errors; the writes go on
                self.fsync_error = error
            finally:
                os.close(fd)
            _time.sleep(FSYNC_INTERVAL)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            fd = self._fd
        self._dirty.set()
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        self._thread.join(timeout=5)


def is_recording(folder: str | os.PathLike) -> bool:
    """Whether a live recorder (of any process on this machine) holds ``folder``'s events.jsonl."""
    try:
        fd = os.open(Path(folder) / EVENTS_FILE, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # also releases our probe lock
    return False


@dataclass(frozen=True)
class EventLog:
    """Parsed ``events.jsonl``.

    ``events`` are ``(line_number, dict)``; ``torn_line`` is the number of an incomplete last line
    (a process killed while writing it), ignored, or None.
    """

    path: Path
    header: dict
    events: tuple[tuple[int, dict], ...]
    footer: dict | None
    torn_line: int | None

    @property
    def complete(self) -> bool:
        return self.footer is not None


def _require_time(obj: dict, key: str, path: Path, number: int, what: str) -> None:
    """``obj[key]`` must be a finite number (unix seconds), else a ValueError naming the line."""
    value = obj.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(
            f"{path} line {number}: {what}'s {key!r} must be a finite number (unix seconds), "
            f"got {value!r}; the file was edited or is corrupt"
        )


def _checked_header(obj: dict, path: Path) -> dict:
    """Line 1: a header of this format and version with a finite ``started``."""
    if obj.get("kind") != "header" or obj.get("format") != FORMAT:
        raise ValueError(f"{path} line 1 is not a {FORMAT} header")
    if obj.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{path} line 1: format version {obj.get('format_version')!r} is not "
            f"supported (this workbench reads version {FORMAT_VERSION})"
        )
    _require_time(obj, "started", path, 1, "the header")
    return obj


def _check_event(obj: dict, path: Path, number: int, last_seq: int | None, known) -> None:
    """An event line: its fields and types, a finite time, a seq after ``last_seq``, a known name."""
    missing = {"seq", "time", "name", "args"} - set(obj)
    if missing:
        raise ValueError(f"{path} line {number}: event lacks {sorted(missing)}")
    if (
        not isinstance(obj["seq"], int)
        or isinstance(obj["seq"], bool)
        or not isinstance(obj["args"], dict)
        or not isinstance(obj["name"], str)
    ):
        raise ValueError(
            f"{path} line {number}: seq must be an integer, name a string and args an object"
        )
    _require_time(obj, "time", path, number, "the event")
    if last_seq is not None and obj["seq"] <= last_seq:
        raise ValueError(
            f"{path} line {number}: seq {obj['seq']} does not follow {last_seq}"
        )
    if known is not None and obj["name"] not in known:
        raise ValueError(
            f"{path} line {number}: unknown event name {obj['name']!r} "
            f"(known: {', '.join(known)})"
        )


def read_events(folder: str | os.PathLike, *, check_names: bool = True) -> EventLog:
    """Parse and validate a session's ``events.jsonl``.

    Raises
    ------
    ValueError
        Missing file, bad header (or its ``started`` not a finite number), a corrupt line (named
        by number), an event whose ``time`` is not a finite number, non-increasing ``seq``, an
        unknown event name, a footer whose ``closed`` is not a finite number, or lines after the
        footer. A torn *last* line (no final newline and not
        valid JSON) is tolerated and reported in ``torn_line``.
    """
    path = Path(folder) / EVENTS_FILE
    if not path.is_file():
        raise ValueError(f"{path} does not exist; is {folder} a session folder?")
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    ends_with_newline = raw.endswith(b"\n")
    if ends_with_newline:
        lines = lines[:-1]
    if not lines or not lines[0].strip():
        raise ValueError(f"{path} is empty: the session has no header line")
    known = OPERATIONS if check_names else None
    header_obj: dict | None = None
    events: list[tuple[int, dict]] = []
    footer: dict | None = None
    torn: int | None = None
    last_seq: int | None = None
    for index, line in enumerate(lines):
        number = index + 1
        is_last = index == len(lines) - 1
        try:
            obj = json.loads(line)
            if not isinstance(obj, dict):
                raise ValueError("not a JSON object")
        except ValueError as error:
            if is_last and not ends_with_newline and number > 1:
                torn = number
                break
            raise ValueError(
                f"{path} line {number} is corrupt ({error}); the session can be replayed only up "
                f"to line {number - 1} (copy the folder and cut the file there)"
            ) from None
        if number == 1:
            header_obj = _checked_header(obj, path)
            continue
        if footer is not None:
            raise ValueError(f"{path} line {number}: data after the footer line")
        if obj.get("kind") == "footer":
            _require_time(obj, "closed", path, number, "the footer")
            footer = obj
            continue
        _check_event(obj, path, number, last_seq, known)
        last_seq = obj["seq"]
        events.append((number, obj))
    assert header_obj is not None
    return EventLog(path, header_obj, tuple(events), footer, torn)
