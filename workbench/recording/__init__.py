"""Recording of a Session's events and outputs; replay from the event log; the session list.

A recorded session is a folder ``<sessions_dir>/<UTC time YYYYmmddTHHMMSSZ>-<short id>/`` with

``events.jsonl``
    The source of truth. Line 1 is a header (``"kind": "header"``: format version, package
    version, dataset path and sha256, model settings, the state when recording started). Every
    accepted Session event follows as one object ``{"seq", "time", "name", "args"}`` (plus the
    loaded file's ``"dataset"`` hashes for ``load_demonstrations``), written with one ``write``
    call on an ``O_APPEND`` descriptor as soon as the event is accepted (so a killed process loses
    at most the line being written) and fsync-ed by a background thread at most every
    :data:`FSYNC_INTERVAL` seconds.
    A clean :meth:`Recorder.close` appends a footer (``"kind": "footer"``); a session without it
    is *incomplete*.
``session.rrd``
    The rerun recording of the same session (rerun-sdk), written as the session goes, off the
    calling thread; see :class:`RerunLogger` for the entities and timelines.

``replay(folder)`` re-runs ``events.jsonl`` through a fresh headless Session (the dataset is
checked against the recorded hash) and optionally writes a regenerated ``.rrd``.

Modules (each imports only modules listed above it, never names from this ``__init__``):

- :mod:`~workbench.recording.provenance`: dataset file and content hashes
- :mod:`~workbench.recording.events`: the ``events.jsonl`` format, its writer and reader (JSON
  values via :func:`workbench.io.to_json`, strict: the Session accepts finite numbers only)
- :mod:`~workbench.recording.catalog`: the sessions directory (new folders, list, resolve)
- :mod:`~workbench.recording.snapshot`: what the rerun logger needs from one event
- :mod:`~workbench.recording.rerun_log`: ``session.rrd`` (entities, timelines, blueprint)
- :mod:`~workbench.recording.recorder`: the live :class:`Recorder` and the open recorders
- :mod:`~workbench.recording.playback`: :func:`replay`

This package imports the Session; the Session never imports it.
"""

from workbench.recording.catalog import SessionInfo, list_sessions, resolve_session
from workbench.recording.events import (
    EVENTS_FILE,
    FORMAT,
    FORMAT_VERSION,
    FSYNC_INTERVAL,
    EventLog,
    header,
    read_events,
)
from workbench.recording.playback import replay
from workbench.recording.provenance import demoset_sha256, file_sha256
from workbench.recording.recorder import (
    MAX_BACKLOG,
    Recorder,
    record,
    recorder_for,
    stop_recording,
    wait_recording,
)
from workbench.recording.rerun_log import (
    RRD_FILE,
    RRD_FLUSH_INTERVAL,
    TUBE_ELLIPSOIDS,
    RerunLogger,
    default_blueprint,
)
from workbench.recording.snapshot import Snapshot, SnapshotTaker, model_text

__all__ = [
    "EVENTS_FILE",
    "FORMAT",
    "FORMAT_VERSION",
    "FSYNC_INTERVAL",
    "MAX_BACKLOG",
    "RRD_FILE",
    "RRD_FLUSH_INTERVAL",
    "TUBE_ELLIPSOIDS",
    "EventLog",
    "Recorder",
    "RerunLogger",
    "SessionInfo",
    "Snapshot",
    "SnapshotTaker",
    "default_blueprint",
    "demoset_sha256",
    "file_sha256",
    "header",
    "list_sessions",
    "model_text",
    "read_events",
    "record",
    "recorder_for",
    "replay",
    "resolve_session",
    "stop_recording",
    "wait_recording",
]
