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

This module imports the Session; the Session never imports it.
"""

from __future__ import annotations

import atexit
import contextlib
import datetime as _dt
import hashlib
import inspect
import json
import math
import os
import queue
import threading
import time as _time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench import __version__
from workbench.session import OPERATIONS

__all__ = [
    "EVENTS_FILE",
    "FORMAT",
    "FORMAT_VERSION",
    "RRD_FILE",
    "EventLog",
    "Recorder",
    "RerunLogger",
    "SessionInfo",
    "default_blueprint",
    "list_sessions",
    "read_events",
    "record",
    "recorder_for",
    "replay",
    "resolve_session",
    "stop_recording",
    "wait_recording",
]

FORMAT = "tpgmm-workbench-session"
FORMAT_VERSION = 1
EVENTS_FILE = "events.jsonl"
RRD_FILE = "session.rrd"
RRD_FLUSH_INTERVAL = 0.2
"""Seconds between blocking flushes of the rerun stream (a flush is started after every batch)."""
MAX_BACKLOG = 256
"""Snapshots the background rerun logger may fall behind by before an event waits for it."""
FSYNC_INTERVAL = 0.25
"""Seconds between background fsyncs of ``events.jsonl`` (a SIGKILL loses nothing written)."""

_MODEL_EVENTS = frozenset({"refit", "reset", "load_demonstrations", "select_model_size"})
TUBE_ELLIPSOIDS = 50
"""Ellipsoids (1 sigma of the position covariance) logged along the flow tube per reproduction."""
_DEFAULT_COLORS = ((0, 0, 0), (0, 0, 255), (255, 0, 0), (0, 160, 0), (200, 120, 0), (140, 0, 200))


# --------------------------------------------------------------------------- small helpers


def _utc_stamp(unix: float) -> str:
    return _dt.datetime.fromtimestamp(unix, _dt.UTC).strftime("%Y%m%dT%H%M%SZ")


def _utc_iso(unix: float) -> str:
    return _dt.datetime.fromtimestamp(unix, _dt.UTC).isoformat(timespec="milliseconds")


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 hex digest of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _jsonable(value: Any) -> Any:
    """Plain JSON types from numpy scalars/arrays, tuples and mappings."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def _dumps(obj: Any) -> bytes:
    return (json.dumps(_jsonable(obj), allow_nan=False, separators=(",", ":")) + "\n").encode()


def _dataset_path(session: Any) -> Path | None:
    path = getattr(session, "dataset_path", None)
    return None if path is None else Path(path).resolve()


def demoset_sha256(demoset: Any) -> str:
    """sha256 of a demonstration set's content (frame names, each demo's data, A, b, available)."""
    digest = hashlib.sha256(json.dumps(list(demoset.frame_names)).encode())
    for demo in demoset.demos:
        for array in (demo.data, demo.A, demo.b, demo.available):
            array = np.ascontiguousarray(array)
            digest.update(f"{array.dtype.str}{array.shape}".encode())
            digest.update(array.tobytes())
    return digest.hexdigest()


def _dataset_record(path: Path | None, demoset: Any = None) -> dict:
    """Where the demonstrations came from and their hashes (file bytes and loaded content)."""
    record: dict[str, Any] = {"path": None if path is None else str(path), "sha256": None}
    if path is not None:
        record["sha256"] = file_sha256(path)
        sidecar = path.with_suffix(".json")
        if sidecar != path and sidecar.is_file():
            record["sidecar_sha256"] = file_sha256(sidecar)
    if demoset is not None:
        record["data_sha256"] = demoset_sha256(demoset)
    return record


def _state(session: Any) -> dict:
    """The user-visible state that events change (what replay must restore before events)."""
    return _jsonable(
        {
            "poses": dict(session.poses),
            "observed": dict(session.observed),
            "windows": dict(getattr(session, "windows", {}) or {}),
            "time": float(getattr(session, "time", 0.0)),
            "confidence_threshold": getattr(session, "confidence_threshold", None),
        }
    )


def _frame_color(name: str, index: int) -> tuple[int, int, int]:
    try:
        from workbench.tasks.dust import FRAME_COLORS
    except ImportError:  # pragma: no cover - tasks helper's module not present
        FRAME_COLORS = {}
    color = FRAME_COLORS.get(name)
    return tuple(color) if color is not None else _DEFAULT_COLORS[index % len(_DEFAULT_COLORS)]


def _table_height() -> float:
    try:
        from workbench.tasks.dust import TABLE_HEIGHT
    except ImportError:  # pragma: no cover
        return 0.0
    return float(TABLE_HEIGHT)


def _positions(points: np.ndarray) -> np.ndarray:
    """The first three output columns as 3D points, ``(N, D) -> (N, 3)`` (zero padded)."""
    out = np.zeros((points.shape[0], 3))
    n = min(3, points.shape[1])
    out[:, :n] = points[:, :n]
    return out


# --------------------------------------------------------------------------- snapshots


@dataclass(frozen=True)
class Snapshot:
    """What the rerun logger needs from one event, taken on the calling thread.

    ``reproduction``/``gate``/``model_text``/``demos`` are ``None`` when unchanged since the previous
    snapshot, so the logger skips them (cheap set_time / drag events).
    """

    seq: int
    time: float
    name: str
    args: dict
    frame_names: tuple[str, ...]
    poses: dict
    observed: dict
    windows: dict
    cursor: float
    threshold: float | None
    reproduction: Any = None
    gate: np.ndarray | None = None
    model_text: str | None = None
    demos: tuple[np.ndarray, ...] | None = None


def model_text(session: Any) -> str:
    """Markdown of the session's model settings and fitted parameters."""
    lines = ["# TP-GMM model", "", "## Settings", ""]
    for key, value in (getattr(session, "settings", {}) or {}).items():
        lines.append(f"- `{key}` = {value!r}")
    model = getattr(session, "model", None)
    if model is not None and hasattr(model, "priors_"):
        names = list(session.frame_names)
        lines += ["", "## Fit", ""]
        for attr in ("n_iter_", "converged_", "log_likelihood_"):
            if hasattr(model, attr):
                lines.append(f"- `{attr}` = {getattr(model, attr)!r}")
        with np.printoptions(precision=4, suppress=True, linewidth=120):
            lines += ["", "## Priors", "", f"    {np.asarray(model.priors_)}", ""]
            means = np.asarray(model.means_)
            covs = np.asarray(model.covariances_)
            for j in range(means.shape[0]):
                name = names[j] if j < len(names) else str(j)
                lines += [f"## Frame `{name}`", "", "means (K, d):", ""]
                lines += ["    " + row for row in str(means[j]).splitlines()]
                std = np.sqrt(np.clip(np.diagonal(covs[j], axis1=-2, axis2=-1), 0.0, None))
                lines += ["", "standard deviations (K, d):", ""]
                lines += ["    " + row for row in str(std).splitlines()]
                lines.append("")
    return "\n".join(lines)


class SnapshotTaker:
    """Builds :class:`Snapshot` s of a session, detecting which outputs changed."""

    def __init__(self) -> None:
        self._reproduction: Any = None
        self._gate: np.ndarray | None = None
        self._model: Any = None
        self._demoset: Any = None

    def take(self, seq: int, time: float, name: str, args: dict, session: Any) -> Snapshot:
        rep = session.reproduction
        gate = np.array(session.confidence_gate, dtype=bool, copy=True)
        rep_changed = rep is not self._reproduction
        gate_changed = self._gate is None or not np.array_equal(gate, self._gate)
        model = getattr(session, "model", None)
        model_changed = (
            self._reproduction is None or model is not self._model or name in _MODEL_EVENTS
        )
        demoset = getattr(session, "demoset", None)
        demos = None
        if demoset is not None and demoset is not self._demoset:
            demos = tuple(_positions(np.asarray(d.data)[:, 1:]) for d in demoset.demos)
        self._reproduction, self._gate, self._model, self._demoset = rep, gate, model, demoset
        return Snapshot(
            seq=int(seq),
            time=float(time),
            name=name,
            args=dict(args),
            frame_names=tuple(session.frame_names),
            poses={k: tuple(float(x) for x in v) for k, v in session.poses.items()},
            observed={k: bool(v) for k, v in session.observed.items()},
            windows={k: tuple(v) for k, v in (getattr(session, "windows", {}) or {}).items()},
            cursor=float(getattr(session, "time", 0.0)),
            threshold=getattr(session, "confidence_threshold", None),
            reproduction=rep if rep_changed else None,
            gate=gate if gate_changed else None,
            model_text=model_text(session) if model_changed else None,
            demos=demos,
        )


# --------------------------------------------------------------------------- rerun


def default_blueprint():
    """The layout a recording opens with: 3D scene | importance, precision, event log (tabs with
    the confidence gate, values at the time slider, observed flags and the model)."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="Scene"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots/importance", name="Importance per frame"),
                rrb.TimeSeriesView(origin="plots/precision", name="Precision (log10 |Σ⁻¹|)"),
                rrb.Tabs(
                    rrb.TextLogView(origin="events", name="Event log"),
                    rrb.TimeSeriesView(origin="plots/confidence_gate", name="Confidence gate"),
                    rrb.TimeSeriesView(origin="cursor", name="At the time slider"),
                    rrb.TimeSeriesView(origin="state/observed", name="Observed flags"),
                    rrb.TextDocumentView(origin="model", name="Model"),
                ),
                row_shares=[2, 2, 1.5],
            ),
            column_shares=[3, 2],
        ),
        # Opens on the reproduction's time axis (the final state, the broom playing back, the
        # importance/precision curves over t); switch the timeline to `event` to scrub history.
        rrb.TimePanel(timeline="time"),
        collapse_panels=False,
    )


class _Yielding:
    """A RecordingStream whose ``log``/``send_columns`` give up the GIL after each call, so a
    background logger never holds the calling thread up for a whole switch interval (5 ms)."""

    def __init__(self, rec: Any) -> None:
        self._rec = rec

    def log(self, *args: Any, **kwargs: Any) -> None:
        self._rec.log(*args, **kwargs)
        _time.sleep(0)

    def send_columns(self, *args: Any, **kwargs: Any) -> None:
        self._rec.send_columns(*args, **kwargs)
        _time.sleep(0)

    def set_time(self, *args: Any, **kwargs: Any) -> None:
        self._rec.set_time(*args, **kwargs)


class RerunLogger:
    """Writes :class:`Snapshot` s to a rerun ``.rrd`` file.

    Timelines: ``event`` (sequence number of the Session event), ``wall_time`` (the event's unix
    time) and ``time`` (the reproduction's time axis, seconds). Per-event state is logged at
    ``time = 0`` so that it is visible (latest-at) on the ``time`` timeline too.

    Entities (rows of ``plots/*`` and ``world/broom`` carry both ``time`` and ``event``):

    - ``world/demos``: the demonstrations, static line strips
    - ``world/frames`` (+ ``/heading``): frame positions and yaw arrows, grey when unobserved
    - ``world/gmr``: GMR mean, line strip; ``world/gmr/orientation``: broom orientation arrows
    - ``world/tube``: flow tube, 1-sigma ellipsoids of the position covariance
    - ``world/cursor``: the broom at the session's time slider
    - ``world/broom``: its transform over the ``time`` axis (playback); ``world/broom/stick``
    - ``plots/importance`` (one series per frame), ``plots/precision/log10``,
      ``plots/precision/threshold``, ``plots/confidence_gate`` (1 = gated): over ``time``
    - ``cursor/importance``, ``cursor/log10_precision``, ``state/observed``: one row per event
    - ``events``: text log, one line per event; ``model``: the model as markdown
    """

    def __init__(
        self,
        path: Path,
        recording_id: str,
        *,
        application_id: str = "tpgmm-workbench",
        yield_gil: bool = False,
    ):
        import rerun as rr

        self._rr = rr
        self.path = Path(path)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.out = _Yielding(self.rec) if yield_gil else self.rec
        self.rec.set_log_tick_enabled(False)
        self.rec.set_log_time_enabled(False)
        self.rec.save(str(self.path), default_blueprint=default_blueprint())
        self._static_done = False
        self._poses: dict | None = None
        self._observed: dict | None = None
        self._threshold: float | None = None
        self._rep: Any = None
        self._rep_t = np.zeros(1)
        self._cursor: tuple | None = None
        self._last_flush = -math.inf

    def _static(self, snap: Snapshot) -> None:
        """Names, colours and radii, logged once as static components (not per event)."""
        rr, rec = self._rr, self.out
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        names = list(snap.frame_names)
        colors = [_frame_color(n, i) for i, n in enumerate(names)]
        self._colors = np.array(colors, dtype=np.uint8)
        for path in ("plots/importance", "cursor/importance", "state/observed"):
            rec.log(path, rr.SeriesLines(names=names, colors=colors), static=True)
        series = {
            "plots/precision/log10": ("log10 |Σ⁻¹|", (30, 30, 30)),
            "plots/precision/threshold": ("threshold", (200, 0, 0)),
            "plots/confidence_gate": ("gated (wait)", (200, 0, 0)),
            "cursor/log10_precision": ("log10 |Σ⁻¹| at the slider", (30, 30, 30)),
        }
        for path, (label, color) in series.items():
            rec.log(path, rr.SeriesLines(names=label, colors=color), static=True)
        orange, brown = (240, 140, 0), (120, 70, 0)
        rec.log("world/gmr", rr.LineStrips3D.from_fields(colors=orange, radii=0.003), static=True)
        rec.log("world/gmr/orientation", rr.Arrows3D.from_fields(colors=brown), static=True)
        rec.log(
            "world/broom/stick",
            rr.Arrows3D(origins=[[0.0, 0.0, 0.0]], vectors=[[0.1, 0.0, 0.0]], colors=brown,
                        radii=0.008),
            static=True,
        )
        rec.log(
            "world/tube",
            rr.Ellipsoids3D.from_fields(colors=(240, 140, 0, 60), fill_mode="solid"),
            static=True,
        )
        rec.log("world/cursor", rr.Arrows3D.from_fields(colors=orange, radii=0.006), static=True)
        rec.log("world/frames", rr.Points3D.from_fields(radii=0.012), static=True)
        self._static_done = True

    def log(self, snap: Snapshot) -> None:
        """Log one snapshot: only what changed since the previous one (call :meth:`flush` after
        a batch)."""
        rr, rec = self._rr, self.out
        if not self._static_done:
            self._static(snap)
        if snap.demos is not None:
            rec.log(
                "world/demos",
                rr.LineStrips3D(list(snap.demos), colors=(150, 150, 150), radii=0.002),
                static=True,
            )
        rec.set_time("event", sequence=snap.seq)
        rec.set_time("wall_time", timestamp=snap.time)
        rec.set_time("time", duration=0.0)
        text = "recording started" if snap.seq < 0 else f"#{snap.seq} {snap.name}"
        rec.log("events", rr.TextLog(f"{text} {json.dumps(_jsonable(snap.args))}", level="INFO"))
        if snap.poses != self._poses or snap.observed != self._observed:
            self._log_frames(snap)
        if snap.model_text is not None:
            rec.log("model", rr.TextDocument(snap.model_text, media_type="text/markdown"))
        if snap.reproduction is not None:
            self._log_reproduction(snap.seq, snap.reproduction)
        if snap.gate is not None:
            self._series("plots/confidence_gate", snap.seq, snap.gate.astype(float))
        if snap.threshold is not None and snap.threshold != self._threshold:
            self._threshold = snap.threshold
            t = self._rep_t[[0, -1]]
            self._series("plots/precision/threshold", snap.seq, np.full(2, snap.threshold), t)
        self._log_cursor(snap)

    def _series(self, path: str, seq: int, values: np.ndarray, t: np.ndarray | None = None) -> None:
        """Scalars over the reproduction time axis, one batch (``send_columns``)."""
        rr = self._rr
        t = self._rep_t if t is None else t
        self.out.send_columns(
            path,
            indexes=[
                rr.TimeColumn("time", duration=t),
                rr.TimeColumn("event", sequence=np.full(t.shape, seq)),
            ],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
        )

    def _log_frames(self, snap: Snapshot) -> None:
        rr, rec = self._rr, self.out
        z = _table_height()
        names = snap.frame_names
        pose = np.array([snap.poses[n] for n in names], dtype=float)
        pos = np.column_stack([pose[:, :2], np.full(len(names), z)])
        yaw = pose[:, 2] if pose.shape[1] > 2 else np.zeros(len(names))
        heading = 0.08 * np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)])
        if snap.observed != self._observed:
            seen = np.array([snap.observed.get(n, True) for n in names])
            colors = np.where(seen[:, None], self._colors, np.uint8(170))
            labels = [n if ok else f"{n} (hidden)" for n, ok in zip(names, seen, strict=True)]
            rec.log("world/frames", rr.Points3D.from_fields(colors=colors, labels=labels))
            rec.log("world/frames/heading", rr.Arrows3D.from_fields(colors=colors))
            rec.log("state/observed", rr.Scalars(seen.astype(float)))
        if snap.poses != self._poses:
            rec.log("world/frames", rr.Points3D.from_fields(positions=pos))
            rec.log("world/frames/heading", rr.Arrows3D.from_fields(origins=pos, vectors=heading))
        self._poses, self._observed = snap.poses, snap.observed

    def _log_reproduction(self, seq: int, rep: Any) -> None:
        rr, rec = self._rr, self.out
        t = np.asarray(rep.t, dtype=float)
        mean = np.asarray(rep.mean, dtype=float)
        self._rep_t, self._rep = t, rep
        pos = _positions(mean)
        rec.log("world/gmr", rr.LineStrips3D.from_fields(strips=[pos]))
        if mean.shape[1] >= 4:
            step = max(1, len(t) // 25)
            ang = mean[::step, 3]
            vec = 0.05 * np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)])
            rec.log(
                "world/gmr/orientation",
                rr.Arrows3D.from_fields(origins=pos[::step], vectors=vec),
            )
            # the broom along the reproduction's time axis: plays back on the `time` timeline
            half = 0.5 * mean[:, 3]
            zero = np.zeros_like(half)
            rec.send_columns(
                "world/broom",
                indexes=[
                    rr.TimeColumn("time", duration=t),
                    rr.TimeColumn("event", sequence=np.full(t.shape, seq)),
                ],
                columns=rr.Transform3D.columns(
                    translation=pos,
                    quaternion=np.column_stack([zero, zero, np.sin(half), np.cos(half)]),
                ),
            )
        step = max(1, len(t) // TUBE_ELLIPSOIDS)
        half, quat = _ellipsoids(np.asarray(rep.covariance)[::step])
        rec.log(
            "world/tube",
            rr.Ellipsoids3D.from_fields(centers=pos[::step], half_sizes=half, quaternions=quat),
        )
        self._series("plots/importance", seq, rep.importance)
        self._series("plots/precision/log10", seq, rep.log_precision / math.log(10.0))

    def _log_cursor(self, snap: Snapshot) -> None:
        rep = self._rep
        if rep is None:
            return
        rr, rec = self._rr, self.out
        n = int(np.clip(np.searchsorted(self._rep_t, snap.cursor), 0, len(self._rep_t) - 1))
        if self._cursor is not None and n == self._cursor[0] and rep is self._cursor[1]:
            return
        self._cursor = (n, rep)
        mean = np.asarray(rep.mean[n], dtype=float)
        point = _positions(mean[None])
        ang = float(mean[3]) if mean.shape[0] >= 4 else 0.0
        rec.log(
            "world/cursor",
            rr.Arrows3D.from_fields(
                origins=point, vectors=[[0.1 * math.cos(ang), 0.1 * math.sin(ang), 0.0]]
            ),
        )
        rec.log("cursor/importance", rr.Scalars(np.asarray(rep.importance[n], dtype=float)))
        rec.log("cursor/log10_precision", rr.Scalars(float(rep.log_precision[n]) / math.log(10)))

    def flush(self, wait: bool | None = None) -> None:
        """Push logged data to the file. ``wait=None``: wait for it at most every
        :data:`RRD_FLUSH_INTERVAL` seconds, otherwise only start the flush (cheap per event)."""
        now = _time.monotonic()
        if wait is None:
            wait = now - self._last_flush >= RRD_FLUSH_INTERVAL
        if wait:
            self._last_flush = now
            self.rec.flush()
        else:
            self.rec.flush(timeout_sec=0.0)

    def close(self) -> None:
        """Flush and finalize the file (writes the rrd footer)."""
        import rerun_bindings as bindings

        self.rec.flush()
        bindings.finalize_deferred_sinks(recording=self.rec.to_native())
        self.rec.disconnect()


def _ellipsoids(cov: np.ndarray, n_sigma: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes ``(N, 3)`` and quaternions ``(N, 4)`` (x, y, z, w) of the position block of
    covariances ``(N, D, D)`` (zero padded to 3D)."""
    n = min(3, cov.shape[-1])
    block = np.zeros((cov.shape[0], 3, 3))
    block[:, :n, :n] = cov[:, :n, :n]
    evals, rot = np.linalg.eigh(block)
    rot[:, :, 2] *= np.sign(np.linalg.det(rot))[:, None]  # proper rotations
    m = rot
    w = 0.5 * np.sqrt(np.clip(1.0 + m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2], 0.0, None))
    x = 0.5 * np.sqrt(np.clip(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], 0.0, None))
    y = 0.5 * np.sqrt(np.clip(1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2], 0.0, None))
    z = 0.5 * np.sqrt(np.clip(1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2], 0.0, None))
    x = np.copysign(x, m[:, 2, 1] - m[:, 1, 2])
    y = np.copysign(y, m[:, 0, 2] - m[:, 2, 0])
    z = np.copysign(z, m[:, 1, 0] - m[:, 0, 1])
    quat = np.column_stack([x, y, z, w])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return n_sigma * np.sqrt(np.clip(evals, 0.0, None)), quat


# --------------------------------------------------------------------------- the recorder


class _EventFile:
    """``events.jsonl``: one ``os.write`` per line on an O_APPEND descriptor, background fsync."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        self._lock = threading.Lock()
        self._dirty = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._fsync_loop, name="events-fsync", daemon=True)
        self._thread.start()

    def write(self, obj: Any) -> None:
        data = _dumps(obj)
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
                os.fsync(self._fd)
            _time.sleep(FSYNC_INTERVAL)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            os.fsync(self._fd)
            os.close(self._fd)
        self._dirty.set()
        self._thread.join(timeout=5)


def _session_lock(session: Any) -> Any:
    """The Session's (re-entrant) lock, or a no-op context for sessions without one."""
    lock = getattr(session, "lock", None)
    return lock if lock is not None else contextlib.nullcontext()


class Recorder:
    """Records one Session into a folder; see the module docstring for the format.

    Parameters
    ----------
    session : Session
    folder : Path
        New folder (must not exist yet) to hold ``events.jsonl`` and ``session.rrd``.
    rrd : bool
        Write ``session.rrd`` too.
    threaded : bool
        Log to rerun on a background thread (the calling thread only writes the event line and
        takes a :class:`Snapshot`).
    """

    def __init__(self, session: Any, folder: Path, *, rrd: bool = True, threaded: bool = True):
        self.session = session
        self.folder = Path(folder)
        self.session_id = self.folder.name.rsplit("-", 1)[-1]
        self.folder.mkdir(parents=False, exist_ok=False)
        self._lock = threading.Lock()
        self._closed = False
        self._n_events = 0
        self._last_seq: int | None = None
        self._snapshots = SnapshotTaker()
        self._queue: queue.Queue | None = None
        self._worker: threading.Thread | None = None
        self._error: BaseException | None = None
        self.events = _EventFile(self.folder / EVENTS_FILE)
        self.logger = (
            RerunLogger(self.folder / RRD_FILE, self.session_id, yield_gil=threaded)
            if rrd
            else None
        )
        if self.logger is not None and threaded:
            self._queue = queue.Queue(maxsize=MAX_BACKLOG)
            self._worker = threading.Thread(
                target=self._work, name=f"rerun-{self.session_id}", daemon=True
            )
            self._worker.start()
        # Header, initial snapshot and subscription under the session's lock: no event can slip
        # in between (the Session notifies subscribers while holding it).
        with _session_lock(session):
            started = _time.time()
            self.events.write(header(session, self.session_id, started, RRD_FILE if rrd else None))
            if self.logger is not None:
                self._submit(self._snapshots.take(-1, started, "record", {}, session))
            self._unsubscribe = session.subscribe(self._on_event)

    # events -------------------------------------------------------------
    def _on_event(self, event: Any, session: Any) -> None:
        with self._lock:
            if self._closed:
                return
            line: dict[str, Any] = {
                "seq": int(event.seq),
                "time": float(event.time),
                "name": str(event.name),
                "args": _jsonable(dict(event.args)),
            }
            if event.name == "load_demonstrations":
                line["dataset"] = _dataset_record(_dataset_path(session), session.demoset)
            self.events.write(line)
            self._n_events += 1
            self._last_seq = line["seq"]
            if self.logger is not None:
                self._submit(
                    self._snapshots.take(event.seq, event.time, event.name, event.args, session)
                )

    def _submit(self, snap: Snapshot) -> None:
        if self._queue is None:
            self.logger.log(snap)
            self.logger.flush()
        else:
            self._queue.put(snap)

    def _work(self) -> None:
        assert self._queue is not None and self.logger is not None
        while True:
            item = self._queue.get()
            batch = [item]
            while True:  # drain what is waiting, then flush once per batch
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            stop = False
            for snap in batch:
                if snap is None:
                    stop = True
                    continue
                try:
                    self.logger.log(snap)
                except Exception as error:  # keep recording events; report at close
                    self._error = error
            self.logger.flush()
            for _ in batch:
                self._queue.task_done()
            if stop:
                return

    def wait(self) -> None:
        """Block until every submitted event has been logged to rerun and flushed."""
        if self._queue is not None:
            self._queue.join()

    @property
    def n_events(self) -> int:
        return self._n_events

    def close(self) -> None:
        """Stop recording: unsubscribe, finish the rrd, append the footer. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._unsubscribe()
        if self._worker is not None:
            self._queue.put(None)
            self._worker.join()
        if self.logger is not None:
            self.logger.close()
        footer = {
            "kind": "footer",
            "closed": _time.time(),
            "n_events": self._n_events,
            "last_seq": self._last_seq,
        }
        if self._error is not None:
            footer["rrd_error"] = repr(self._error)
        self.events.write(footer)
        self.events.close()
        with _RECORDERS_LOCK:
            _RECORDERS.pop(self.folder.resolve(), None)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def header(session: Any, session_id: str, started: float, rrd: str | None) -> dict:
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
        "dataset": _dataset_record(_dataset_path(session), getattr(session, "demoset", None)),
        "settings": _jsonable(dict(getattr(session, "settings", {}) or {})),
        "initial_state": _state(session),
        "prior_events": len(getattr(session, "events", ()) or ()),
        "rrd": rrd,
    }


_RECORDERS: dict[Path, Recorder] = {}
_RECORDERS_LOCK = threading.Lock()


def _new_folder(sessions_dir: Path) -> Path:
    sessions_dir.mkdir(parents=True, exist_ok=True)
    for _ in range(100):
        folder = sessions_dir / f"{_utc_stamp(_time.time())}-{uuid.uuid4().hex[:8]}"
        if not folder.exists():
            return folder
    raise ValueError(f"could not create a unique session folder in {sessions_dir}")


def record(
    session: Any, sessions_dir: str | os.PathLike = "sessions", rrd: bool = True,
    *, threaded: bool = True,
) -> Path:
    """Record ``session`` from now on into a new folder under ``sessions_dir``.

    Parameters
    ----------
    session : Session
    sessions_dir : path
        Parent directory (created if missing); each call makes its own
        ``<UTC YYYYmmddTHHMMSSZ>-<8 hex>`` folder, so concurrent sessions never share files.
    rrd : bool
        Also write ``session.rrd`` (rerun) as the session goes.
    threaded : bool
        Log to rerun off the calling thread (default).

    Returns
    -------
    Path
        The session folder. Stop with :func:`stop_recording` (folder or session); open recorders
        are closed cleanly at interpreter exit.
    """
    folder = _new_folder(Path(sessions_dir))
    recorder = Recorder(session, folder, rrd=rrd, threaded=threaded)  # mkdir: fails if taken
    with _RECORDERS_LOCK:
        _RECORDERS[folder.resolve()] = recorder
    return folder


def recorder_for(target: Any) -> Recorder | None:
    """The open :class:`Recorder` of a session folder or of a Session, or None."""
    with _RECORDERS_LOCK:
        if isinstance(target, (str, os.PathLike)):
            return _RECORDERS.get(Path(target).resolve())
        for recorder in _RECORDERS.values():
            if recorder.session is target:
                return recorder
    return None


def stop_recording(target: Any) -> None:
    """Close the recorder of a session folder or of a Session (footer, finished rrd)."""
    recorder = recorder_for(target)
    if recorder is not None:
        recorder.close()


def wait_recording(target: Any) -> None:
    """Block until the rerun log of a folder's or Session's recorder has caught up."""
    recorder = recorder_for(target)
    if recorder is not None:
        recorder.wait()


@atexit.register
def _close_all() -> None:
    for recorder in list(_RECORDERS.values()):
        try:
            recorder.close()
        except Exception:  # pragma: no cover - best effort at exit
            pass


# --------------------------------------------------------------------------- reading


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


def read_events(folder: str | os.PathLike, *, check_names: bool = True) -> EventLog:
    """Parse and validate a session's ``events.jsonl``.

    Raises
    ------
    ValueError
        Missing file, bad header, a corrupt line (named by number), non-increasing ``seq``, an
        unknown event name, or lines after the footer. A torn *last* line (no final newline and not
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
            if obj.get("kind") != "header" or obj.get("format") != FORMAT:
                raise ValueError(f"{path} line 1 is not a {FORMAT} header")
            if obj.get("format_version") != FORMAT_VERSION:
                raise ValueError(
                    f"{path} line 1: format version {obj.get('format_version')!r} is not "
                    f"supported (this workbench reads version {FORMAT_VERSION})"
                )
            header_obj = obj
            continue
        if footer is not None:
            raise ValueError(f"{path} line {number}: data after the footer line")
        if obj.get("kind") == "footer":
            footer = obj
            continue
        missing = {"seq", "time", "name", "args"} - set(obj)
        if missing:
            raise ValueError(f"{path} line {number}: event lacks {sorted(missing)}")
        if not isinstance(obj["seq"], int) or not isinstance(obj["args"], dict):
            raise ValueError(f"{path} line {number}: seq must be an integer and args an object")
        if last_seq is not None and obj["seq"] <= last_seq:
            raise ValueError(
                f"{path} line {number}: seq {obj['seq']} does not follow {last_seq}"
            )
        if known is not None and obj["name"] not in known:
            raise ValueError(
                f"{path} line {number}: unknown event name {obj['name']!r} "
                f"(known: {', '.join(known)})"
            )
        last_seq = obj["seq"]
        events.append((number, obj))
    assert header_obj is not None
    return EventLog(path, header_obj, tuple(events), footer, torn)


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
            log = read_events(folder, check_names=False)
        except ValueError as error:
            infos.append(SessionInfo(folder, folder.name, None, 0.0, 0, None, False, error=str(error)))
            continue
        start = float(log.header.get("started", 0.0))
        times = [e["time"] for _, e in log.events]
        end = float(log.footer["closed"]) if log.footer else (max(times) if times else start)
        infos.append(
            SessionInfo(
                path=folder,
                session_id=str(log.header.get("session_id", folder.name)),
                start=_dt.datetime.fromtimestamp(start, _dt.UTC),
                duration=max(0.0, end - start),
                n_events=len(log.events),
                dataset=(log.header.get("dataset") or {}).get("path"),
                complete=log.complete,
                torn_line=log.torn_line,
            )
        )
    return infos


# --------------------------------------------------------------------------- replay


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


def _check_dataset(record_: Mapping, where: str) -> Path | None:
    path = record_.get("path")
    if path is None:
        return None
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{where}: dataset {path} is missing; restore it to replay this session")
    digest = file_sha256(path)
    if record_.get("sha256") and digest != record_["sha256"]:
        raise ValueError(
            f"{where}: dataset {path} changed since the session was recorded "
            f"(sha256 {digest[:12]}… != recorded {str(record_['sha256'])[:12]}…)"
        )
    sidecar = path.with_suffix(".json")
    if record_.get("sidecar_sha256") and (
        not sidecar.is_file() or file_sha256(sidecar) != record_["sidecar_sha256"]
    ):
        raise ValueError(f"{where}: dataset sidecar {sidecar} is missing or changed")
    return path


def _check_content(session: Any, record_: Mapping, where: str) -> None:
    expected = record_.get("data_sha256")
    if expected and demoset_sha256(session.demoset) != expected:
        name = record_.get("path") or "the bundled dataset"
        raise ValueError(
            f"{where}: the demonstrations of {name} differ from the recorded ones "
            f"(content sha256 mismatch); replay needs the dataset the session was recorded with"
        )


def _session_kwargs(session_cls: type, settings: Mapping) -> dict:
    params = inspect.signature(session_cls).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return dict(settings)
    return {k: v for k, v in settings.items() if k in params and k != "dataset"}


def _restore_state(session: Any, state: Mapping) -> None:
    """Bring a fresh session to a recorded ``initial_state`` (sessions recorded mid-way)."""
    if _state(session) == _jsonable(state):
        return
    for name, pose in state.get("poses", {}).items():
        if list(session.poses[name]) != list(pose):
            session.move_frame(name, *pose)
    for name, window in state.get("windows", {}).items():
        if list(session.windows.get(name, ())) != list(window):
            session.set_observation_window(name, *window)
    for name, flag in state.get("observed", {}).items():
        if bool(session.observed[name]) != bool(flag):
            session.set_observed(name, flag)
    threshold = state.get("confidence_threshold")
    if threshold is not None and session.confidence_threshold != threshold:
        session.set_confidence_threshold(threshold)
    if float(session.time) != float(state.get("time", session.time)):
        session.set_time(state["time"])
    restored = _state(session)
    if restored != _jsonable(state):
        differ = sorted(k for k in restored if restored[k] != _jsonable(state).get(k))
        raise ValueError(f"could not restore the recorded initial state on replay ({differ} differ)")


def replay(
    folder: str | os.PathLike,
    rrd: str | os.PathLike | None = None,
    until: int | None = None,
    *,
    sessions_dir: str | os.PathLike | None = None,
    overwrite: bool = False,
    progress: Callable[[int, dict], None] | None = None,
) -> Any:
    """Re-run a recorded session through a fresh headless Session.

    Parameters
    ----------
    folder : path
        The session folder (or, with ``sessions_dir``, its name there).
    rrd : path, optional
        Write a regenerated rerun recording there. It never touches ``events.jsonl``; writing onto
        an existing file (including the session's own ``session.rrd``) needs ``overwrite=True``.
    until : int, optional
        Stop after the event with this sequence number (inclusive).
    sessions_dir : path, optional
        If given, ``folder`` must lie inside it.
    overwrite : bool
        Allow replacing an existing ``rrd`` file.

    Returns
    -------
    Session
        In the state after the last replayed event. Its ``events`` are the replayed ones (with
        new wall times), preceded, for a session recorded mid-way, by the operations that restored
        the recorded initial state.
    """
    from workbench.session import Session

    folder = resolve_session(folder, sessions_dir)
    log = read_events(folder)
    where = str(log.path)
    if until is not None and not any(e["seq"] == until for _, e in log.events):
        seqs = [e["seq"] for _, e in log.events]
        span = f"{seqs[0]}..{seqs[-1]}" if seqs else "none"
        raise ValueError(f"--until {until}: no event with that seq in {where} (seqs: {span})")
    dataset = _check_dataset(log.header.get("dataset") or {}, f"{where} line 1")
    out: Path | None = None
    if rrd is not None:
        out = Path(rrd).resolve()
        if out == log.path.resolve() or out.suffix != ".rrd":
            raise ValueError(f"--rrd {rrd}: the output must be a new .rrd file, not {out.name}")
        if out.exists() and not overwrite:
            raise ValueError(f"--rrd {rrd}: {out} exists; pass --overwrite to replace it")
        out.parent.mkdir(parents=True, exist_ok=True)
    session = Session(dataset=dataset, **_session_kwargs(Session, log.header.get("settings", {})))
    _check_content(session, log.header.get("dataset") or {}, f"{where} line 1")
    if log.header.get("prior_events"):
        _restore_state(session, log.header.get("initial_state", {}))
    logger = None
    snapshots = SnapshotTaker()
    if out is not None:
        if out.exists():
            out.unlink()
        rid = f"{log.header.get('session_id', folder.name)}-replay"
        logger = RerunLogger(out, rid)
        logger.log(snapshots.take(-1, float(log.header.get("started", 0.0)), "record", {}, session))
    try:
        for number, event in log.events:
            args = event["args"]
            if event["name"] == "load_demonstrations" and event.get("dataset"):
                path = _check_dataset(event["dataset"], f"{where} line {number}")
                args = {**args, "path": str(path)}  # the recorded absolute path
            try:
                session.apply(event["name"], args)
            except ValueError as error:
                raise ValueError(
                    f"{where} line {number}: event #{event['seq']} {event['name']} was refused on "
                    f"replay: {error}"
                ) from None
            if event["name"] == "load_demonstrations":
                _check_content(session, event.get("dataset") or {}, f"{where} line {number}")
            if logger is not None:
                logger.log(
                    snapshots.take(event["seq"], event["time"], event["name"], event["args"], session)
                )
            if progress is not None:
                progress(number, event)
            if until is not None and event["seq"] == until:
                break
    finally:
        if logger is not None:
            logger.close()
    return session
