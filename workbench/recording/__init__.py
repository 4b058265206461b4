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
    calling thread; see :class:`RerunLogger` for the entities and timelines. It is *light*:
    during a drag the full outputs go at most once a second and at the drag's end;
    ``replay(folder, rrd=...)`` writes one with every event at full detail.

``replay(folder)`` re-runs ``events.jsonl`` through a fresh headless Session (the dataset is
checked against the recorded hash) and optionally writes a regenerated ``.rrd``.

Modules (each imports only modules listed above it, never names from this ``__init__``):

- :mod:`~workbench.recording.provenance`: dataset file and content hashes
- :mod:`~workbench.recording.events`: the ``events.jsonl`` format, its writer and reader (JSON
  values via :func:`workbench.io.to_json`, strict: the Session accepts finite numbers only)
- :mod:`~workbench.recording.catalog`: the sessions directory (new folders, list, resolve)
- :mod:`~workbench.recording.retention`: pruning the oldest sessions (by age, by total size)
- :mod:`~workbench.recording.scene_spec`: how the task is drawn (from ``session.task``)
- :mod:`~workbench.recording.snapshot`: what the rerun logger needs from one event
- :mod:`~workbench.recording.event_text`: each event's log line, in words
- :mod:`~workbench.recording.rerun_plots`: the importance and precision plots as line strips
- :mod:`~workbench.recording.rerun_scene`: the static scene and the default blueprint
- :mod:`~workbench.recording.rerun_log`: ``session.rrd`` (entities, timelines; live vs full)
- :mod:`~workbench.recording.recorder`: the live :class:`Recorder` and the open recorders
- :mod:`~workbench.recording.playback`: :func:`replay`, :func:`continue_session` (resume a session
  into a fresh one)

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
    is_recording,
    read_events,
)
from workbench.recording.playback import continue_session, replay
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
    BATCH_TICK,
    FULL_INTERVAL,
    RRD_FILE,
    RRD_FLUSH_INTERVAL,
    TUBE_ELLIPSOIDS,
    RerunLogger,
)
from workbench.recording.rerun_scene import default_blueprint
from workbench.recording.retention import PruneResult, prune, prune_on_start
from workbench.recording.snapshot import Snapshot, SnapshotTaker, model_text

__all__ = [
    "BATCH_TICK",
    "EVENTS_FILE",
    "FULL_INTERVAL",
    "FORMAT",
    "FORMAT_VERSION",
    "FSYNC_INTERVAL",
    "MAX_BACKLOG",
    "PruneResult",
    "RRD_FILE",
    "RRD_FLUSH_INTERVAL",
    "TUBE_ELLIPSOIDS",
    "EventLog",
    "Recorder",
    "RerunLogger",
    "SessionInfo",
    "Snapshot",
    "SnapshotTaker",
    "continue_session",
    "default_blueprint",
    "demoset_sha256",
    "file_sha256",
    "header",
    "is_recording",
    "list_sessions",
    "model_text",
    "prune",
    "prune_on_start",
    "read_events",
    "record",
    "recorder_for",
    "replay",
    "resolve_session",
    "stop_recording",
    "wait_recording",
]
