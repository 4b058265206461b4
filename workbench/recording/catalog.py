"""The sessions directory: a new session's folder name, the list of sessions, finding one.

Each recorded session is a folder ``<sessions_dir>/<UTC time YYYYmmddTHHMMSSZ>-<short id>/``
holding its ``events.jsonl`` (see :mod:`workbench.recording.events`).
"""

from __future__ import annotations

import datetime as _dt
import os
import time as _time
import uuid
from dataclasses import dataclass
from pathlib import Path

from workbench.recording.events import EVENTS_FILE, read_events


def _utc_stamp(unix: float) -> str:
    return _dt.datetime.fromtimestamp(unix, _dt.UTC).strftime("%Y%m%dT%H%M%SZ")


def new_folder(sessions_dir: Path) -> Path:
    """A new, not yet existing session folder path in ``sessions_dir`` (which is created)."""
    sessions_dir.mkdir(parents=True, exist_ok=True)
    for _ in range(100):
        folder = sessions_dir / f"{_utc_stamp(_time.time())}-{uuid.uuid4().hex[:8]}"
        if not folder.exists():
            return folder
    raise ValueError(f"could not create a unique session folder in {sessions_dir}")


@dataclass(frozen=True)
class SessionInfo:
    """One row of :func:`list_sessions`."""

    path: Path
    session_id: str
    start: _dt.datetime | None
    duration: float
    n_events: int
    dataset: str | None
    complete: bool
    torn_line: int | None = None
    error: str | None = None


def _session_info(folder: Path) -> SessionInfo:
    """The :class:`SessionInfo` of one session folder (raises on an unreadable one)."""
    log = read_events(folder, check_names=False)
    start = float(log.header["started"])
    times = [float(e["time"]) for _, e in log.events]
    end = float(log.footer["closed"]) if log.footer else (max(times) if times else start)
    dataset = log.header.get("dataset") or {}
    if not isinstance(dataset, dict):
        raise ValueError(f"{log.path} line 1: 'dataset' must be an object, got {dataset!r}")
    return SessionInfo(
        path=folder,
        session_id=str(log.header.get("session_id", folder.name)),
        start=_dt.datetime.fromtimestamp(start, _dt.UTC),
        duration=max(0.0, end - start),
        n_events=len(log.events),
        dataset=dataset.get("path"),
        complete=log.complete,
        torn_line=log.torn_line,
    )


def list_sessions(sessions_dir: str | os.PathLike = "sessions") -> list[SessionInfo]:
    """The recorded sessions under ``sessions_dir``, oldest first.

    A session is ``complete`` when it was closed cleanly (footer line); a killed one is not. An
    unreadable ``events.jsonl`` is listed with ``error`` set instead of raising.
    """
    root = Path(sessions_dir)
    if not root.is_dir():
        raise ValueError(f"sessions directory {root} does not exist (use --sessions-dir)")
    infos = []
    for folder in sorted(p for p in root.iterdir() if (p / EVENTS_FILE).is_file()):
        try:
            infos.append(_session_info(folder))
        except Exception as error:  # one bad folder must not hide the others: report it
            reason = str(error)
            if str(folder / EVENTS_FILE) not in reason:
                reason = f"{folder / EVENTS_FILE}: {type(error).__name__}: {reason}"
            infos.append(SessionInfo(folder, folder.name, None, 0.0, 0, None, False, error=reason))
    # By recorded start time (folder names only break ties: two sessions started in the same
    # second have names in no particular order); unreadable ones last.
    infos.sort(key=lambda i: (i.start is None, i.start.timestamp() if i.start else 0.0, i.path.name))
    return infos


def resolve_session(session: str | os.PathLike, sessions_dir: str | os.PathLike | None) -> Path:
    """The folder of ``session`` (a folder name or a path), checked to lie in ``sessions_dir``."""
    path = Path(session)
    if sessions_dir is None:
        folder = path.resolve()
    else:
        root = Path(sessions_dir).resolve()
        candidate = path if path.is_absolute() or path.exists() else root / path
        folder = candidate.resolve()
        if not folder.is_relative_to(root) or folder == root:
            raise ValueError(
                f"session path {folder} is outside the sessions directory {root}; pass "
                f"--sessions-dir to replay sessions stored elsewhere"
            )
    if not folder.is_dir():
        raise ValueError(f"session {folder} does not exist (list them with `workbench sessions`)")
    return folder
