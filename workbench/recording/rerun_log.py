"""The rerun side of a recording: ``session.rrd`` written from :class:`Snapshot` s.

Live and replayed recordings differ in detail only. With ``full_interval`` set (the live
recorder), events that come in a stream (a drag, a slider: :data:`STREAMED_EVENTS`) log the full
outputs (flow tube, broom playback, importance, precision, gate) at most once per
``full_interval`` seconds of event time; what is skipped is logged by :meth:`RerunLogger.settle`
when the stream stops (the recorder calls it when no event came for a moment, and at close), at
the last event's sequence number. Every event still logs its log line, the frame poses, the
trajectory and the time slider. Without it (``workbench replay --rrd``), every event is logged at
full detail.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time as _time
from pathlib import Path
from typing import Any

import numpy as np

from workbench.recording.event_text import describe
from workbench.recording.rerun_columns import StreamColumns
from workbench.recording.rerun_plots import PlotBox, axes, end_label, spans, value_range
from workbench.recording.rerun_scene import default_blueprint, log_glyph_style, log_static
from workbench.recording.robot_log import log_execution
from workbench.recording.scene_spec import SceneSpec
from workbench.recording.snapshot import Snapshot

log = logging.getLogger(__name__)

RRD_FILE = "session.rrd"
RRD_FLUSH_INTERVAL = 1.0
"""Seconds between blocking flushes of the rerun stream; in between, rerun's batcher writes the
file on its own tick (:data:`BATCH_TICK`)."""
BATCH_TICK = 1.0
"""Seconds rerun's batcher gathers rows before writing them: each write is one chunk per entity
with its own Arrow schema (about 1 KiB), so a drag's rows are merged into one chunk a second."""
FLUSH_TIMEOUT = 10.0
"""Seconds a blocking flush may take before the file counts as broken (a writer that died on a
full disk must not hold the recorder, and so the session, up for ever)."""
ABANDON_TIMEOUT = 5.0
"""Seconds a broken recording may take to disconnect before it is left behind."""
TUBE_ELLIPSOIDS = 50
"""Ellipsoids (1 sigma of the position covariance) logged along the flow tube per reproduction."""
TICK_STEPS = 8
"""Steps between two broom ticks along the trajectory."""
FULL_INTERVAL = 1.0
"""Seconds of event time between two full-detail logs during a stream of events (live)."""
STREAM_TRAJECTORY_STEPS = 25
"""Points of the trajectory logged at each event of a stream (live); full logs have every step."""
STREAM_STRIDE = 2
"""Steps between two points of the curves and of the tube logged during a stream (live)."""
STREAMED_EVENTS = frozenset({"move_frame", "set_time", "set_observation_window",
                             "set_confidence_threshold"})
"""Events that come many per second while the user drags a gizmo or a slider."""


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

    Timelines: ``event`` (sequence number of the Session event; -1 = recording started),
    ``wall_time`` (the event's unix time) and ``time`` (the reproduction's time axis, s). Per-event
    state is logged at ``time = 0`` so that it is visible (latest-at) on the ``time`` timeline too.

    Entities:

    - ``world/table`` (or ``world/workspace``), ``world/demos`` (faded): static
    - ``world/frames/<name>``: the frame's transform (one per move); its ``shape``, ``outline``,
      ``axis`` and ``label`` are static, their colour grey while the frame is not observed
    - ``world/gmr``: trajectory (every event); ``world/gmr/ticks``: the broom's heading along it
    - ``world/tube``: flow tube, 1-sigma ellipsoids of the position covariance
    - ``world/tool``: the tool's transform over the ``time`` axis (plays back the reproduction)
    - ``world/cursor``: the tool at the session's time slider
    - ``plots/importance/curves``: one line strip per frame (x = reproduction time);
      ``plots/precision/curve``, ``/threshold``, ``/gated`` (spans where the robot waits),
      ``/axes``; ``plots/*/slider``: the time slider. See :mod:`~workbench.recording.rerun_plots`
    - ``cursor/importance``, ``cursor/log10_precision``, ``state/observed``: one row per change
    - ``events``: text log, one line per event saying what it changed; ``model``: markdown
    """

    def __init__(
        self,
        path: Path,
        recording_id: str,
        *,
        application_id: str = "tpgmm-workbench",
        yield_gil: bool = False,
        spec: SceneSpec | None = None,
        full_interval: float | None = None,
    ):
        import rerun as rr

        self._rr = rr
        self.path = Path(path)
        self.full_interval = full_interval
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id,
                                      batcher_config=rr.ChunkBatcherConfig(flush_tick=BATCH_TICK))
        self.out = _Yielding(self.rec) if yield_gil else self.rec
        self.rec.set_log_tick_enabled(False)
        self.rec.set_log_time_enabled(False)
        self.rec.save(str(self.path), default_blueprint=default_blueprint(spec))
        self._spec: SceneSpec | None = None
        self._poses: dict = {}
        self._observed: dict = {}
        self._rep: Any = None
        self._gate: np.ndarray | None = None
        self._threshold: float | None = None
        self._full_state: tuple | None = None
        self._last_full = -math.inf
        self._pending: tuple[int, float] | None = None
        self._cursor: tuple | None = None
        self._slider: float | None = None
        self._cursor_time = 0.0
        self._last_flush = -math.inf
        self._columns = StreamColumns(rr, self.out)
        """The per-event rows of a stream, sent as columns (:mod:`~workbench.recording.rerun_columns`)."""
        self._event_time: tuple[int, float] = (-1, 0.0)
        self._time_is_set = False
        self._axes_box: PlotBox | None = None  # the precision plot's axes last logged
        self._threshold_line: tuple | None = None  # (box, threshold, t0, t1) of the line last logged

    @property
    def pending(self) -> bool:
        """Whether full outputs were skipped and wait for :meth:`settle`."""
        return self._pending is not None

    def log(self, snap: Snapshot) -> None:
        """Log one snapshot: only what changed since the previous one."""
        rr, rec = self._rr, self.out
        if snap.spec is not None and snap.spec != self._spec:
            self._spec = snap.spec
            log_static(rr, rec, snap.spec)
        spec = self._spec
        streamed = self.full_interval is not None and snap.name in STREAMED_EVENTS
        if not streamed:
            self._columns.send()  # a stream's rows before anything this event logs
        if self._pending is not None and not streamed:
            self.settle()  # the end of a stream, at its last event, before this event's changes
        if snap.demos is not None:
            strips = [spec.position(d) for d in snap.demos]
            rec.log("world/demos", rr.LineStrips3D(strips, colors=(120, 120, 120, 90),
                                                   radii=0.0015), static=True)
        self._event_time, self._time_is_set = (snap.seq, snap.time), False
        gated = None  # seconds the robot waits, said in the log line when the gate changed
        rep = snap.reproduction if snap.reproduction is not None else self._rep
        if snap.gate is not None and rep is not None and len(rep.t) > 1:
            gated = float(np.sum(snap.gate) * (rep.t[-1] - rep.t[0]) / (len(rep.t) - 1))
        text = describe(snap.seq, snap.name, snap.args, gated)
        if streamed:
            self._columns.add_event(snap.seq, snap.time, text)
        else:
            self._now()
            rec.log("events", rr.TextLog(text, level="INFO"))
        self._log_frames(snap, streamed)
        if snap.model_text is not None:
            self._now()
            rec.log("model", rr.TextDocument(snap.model_text, media_type="text/markdown"))
        if snap.reproduction is not None:
            self._rep = snap.reproduction
            if streamed:  # compact: the full trajectory follows with the full outputs
                mean = np.asarray(self._rep.mean)
                steps = _compact_steps(len(mean))
                self._columns.add_trajectory(
                    snap.seq, snap.time, spec.position(mean[steps]).astype(np.float32))
        if snap.gate is not None:
            self._gate = snap.gate
        changed = snap.reproduction is not None or snap.gate is not None or (
            snap.threshold is not None and snap.threshold != self._threshold)
        if snap.threshold is not None:
            self._threshold = snap.threshold
        if self._rep is not None and not self._full_is_current():
            if streamed and snap.time - self._last_full < self.full_interval:
                if changed:  # the skipped outputs go at the last event that changed them
                    self._pending = (snap.seq, snap.time)
            else:
                # during a stream, the broom playback waits for its end (settle)
                self._log_full(snap.seq, snap.time, playback=not streamed)
        self._cursor_time = snap.cursor
        if not streamed or snap.cursor != self._slider or not self._pending:
            self._now()
            self._log_cursor(snap.cursor)  # in a stream: when the slider moves, or in full
        if snap.execution is not None:
            self._now()
            log_execution(rr, rec, snap.execution, snap.seq, snap.time, spec)
        if self._columns.full:
            self._columns.send()

    def _now(self) -> None:
        """Set the timelines to the event being logged, once per event (a streamed event that
        only adds rows to the columns sets none)."""
        if not self._time_is_set:
            self._at(*self._event_time)

    def _gate_threshold(self) -> tuple:
        return (None if self._gate is None else self._gate.tobytes(), self._threshold)

    def _full_is_current(self) -> bool:
        """Whether the last full outputs show the current reproduction, gate and threshold."""
        if self._full_state is None:
            return False
        rep, rest = self._full_state
        return rep is self._rep and rest == self._gate_threshold()

    def settle(self) -> None:
        """Log the full outputs skipped during a stream of events, at its last event."""
        self._columns.send()
        if self._pending is None:
            return
        seq, time = self._pending
        if self._full_is_current():  # logged in full at seq, without the playback
            self._pending = None
            self._at(seq, time)
            rep = self._rep
            self._log_playback(seq, np.asarray(rep.t, dtype=float), self._spec.position(rep.mean),
                               self._spec.heading(rep.mean))
        else:
            self._log_full(seq, time, playback=True)
        self._log_cursor(self._cursor_time)

    def _log_trajectory(self, mean: np.ndarray) -> None:
        self.out.log("world/gmr", self._rr.LineStrips3D.from_fields(
            strips=[self._spec.position(mean).astype(np.float32)]))

    def _at(self, seq: int, time: float) -> None:
        rec = self.out
        rec.set_time("event", sequence=seq)
        rec.set_time("wall_time", timestamp=time)
        rec.set_time("time", duration=0.0)
        self._time_is_set = (seq, time) == self._event_time

    def _log_frames(self, snap: Snapshot, streamed: bool = False) -> None:
        rr, rec = self._rr, self.out
        h = self._spec.surface_height
        for name in snap.frame_names:
            pose = snap.poses.get(name)
            if pose is not None and pose != self._poses.get(name):
                if len(pose) == 7:  # a 3D frame: (x, y, z, qw, qx, qy, qz); rerun's quaternion is xyzw
                    translation = [float(v) for v in pose[:3]]
                    quaternion = [float(v) for v in (*pose[4:7], pose[3])]
                else:
                    yaw = pose[2] if len(pose) > 2 else 0.0
                    translation = [pose[0], pose[1], h]
                    quaternion = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
                if streamed:
                    self._columns.add_transform(snap.seq, snap.time, name, translation, quaternion)
                else:
                    self._now()
                    rec.log(f"world/frames/{name}", rr.Transform3D(
                        translation=translation, quaternion=quaternion))
            seen = bool(snap.observed.get(name, True))
            if self._observed.get(name) != seen:
                self._now()
                log_glyph_style(rr, rec, self._spec, name, seen)
        seen_all = [bool(snap.observed.get(n, True)) for n in snap.frame_names]
        if [self._observed.get(n) for n in snap.frame_names] != seen_all:
            self._now()
            rec.log("state/observed", rr.Scalars(np.array(seen_all, dtype=float)))
        self._poses, self._observed = dict(snap.poses), dict(snap.observed)

    def _log_full(self, seq: int, time: float, *, playback: bool) -> None:
        """Trajectory, ticks, tube, importance and precision curves and the gate of the current
        reproduction, at event ``seq``; with ``playback``, the broom along it over ``time``."""
        rr, rec, spec, rep = self._rr, self.out, self._spec, self._rep
        self._columns.send()  # the compact rows of this event first: the full ones win latest-at
        self._at(seq, time)
        self._last_full = time
        self._pending = None if playback else (seq, time)
        self._full_state = (self._rep, self._gate_threshold())
        t = np.asarray(rep.t, dtype=float)
        pos = spec.position(rep.mean)
        heading = spec.heading(rep.mean)
        self._log_trajectory(np.asarray(rep.mean))
        ticks = slice(None, None, TICK_STEPS)
        if heading is not None:
            ang = heading[ticks]
            vec = 0.03 * spec.size / 1.2 * np.column_stack([np.cos(ang), np.sin(ang), 0 * ang])
            strips = np.stack([pos[ticks] - vec, pos[ticks] + vec], axis=1).astype(np.float32)
            rec.log("world/gmr/ticks", rr.LineStrips3D.from_fields(strips=strips))
        stride = 1 if playback else STREAM_STRIDE  # mid-stream: every other step
        step = max(1, len(t) // TUBE_ELLIPSOIDS) * stride
        half, quat = _ellipsoids(np.asarray(rep.covariance)[::step], spec.position_dims)
        rec.log("world/tube", rr.Ellipsoids3D.from_fields(
            centers=pos[::step].astype(np.float32), half_sizes=half.astype(np.float32),
            quaternions=quat.astype(np.float32)))
        self._log_curves(t, stride)
        if playback:
            self._log_playback(seq, t, pos, heading)

    def _log_playback(self, seq: int, t: np.ndarray, pos: np.ndarray,
                      heading: np.ndarray | None) -> None:
        """The tool along the reproduction on the ``time`` timeline (columns, float32)."""
        rr = self._rr
        half_yaw = 0.5 * (heading if heading is not None else np.zeros(len(t)))
        zero = np.zeros_like(half_yaw)
        self.out.send_columns(
            "world/tool",
            indexes=[rr.TimeColumn("time", duration=t),
                     rr.TimeColumn("event", sequence=np.full(t.shape, seq))],
            columns=rr.Transform3D.columns(
                translation=pos.astype(np.float32),
                quaternion=np.column_stack([zero, zero, np.sin(half_yaw), np.cos(half_yaw)]
                                           ).astype(np.float32),
            ),
        )

    def _log_curves(self, t: np.ndarray, stride: int = 1) -> None:
        """Importance and precision curves (every ``stride``-th step, and the last), the threshold
        and the spans where the gate holds the robot."""
        rr, rec, spec, rep = self._rr, self.out, self._spec, self._rep
        names = list(spec.frame_names)
        box = PlotBox(*spec.time_range, 0.0, 1.0)
        keep = np.unique(np.r_[np.arange(0, len(t), stride), len(t) - 1])
        importance = np.asarray(rep.importance, dtype=float)[keep]
        rec.log("plots/importance/curves", rr.LineStrips2D(  # named in the static legend
            [box.points(t[keep], importance[:, j]) for j in range(len(names))],
            colors=[spec.colors[n] for n in names]))
        log10 = np.asarray(rep.log_precision, dtype=float) / math.log(10.0)
        threshold = self._threshold if self._threshold is not None else math.nan
        box = PlotBox(*spec.time_range, *value_range(log10, threshold))
        if self._axes_box != box:  # (the axes and the threshold line change only with these)
            strips, points, labels = axes(box, "log10 |Σ⁻¹|")
            rec.log("plots/precision/axes", rr.LineStrips2D(strips))
            rec.log("plots/precision/axes/labels", rr.Points2D(points, labels=labels))
        rec.log("plots/precision/curve", rr.LineStrips2D([box.points(t[keep], log10[keep])]))
        self._axes_box, was = box, self._threshold_line
        self._threshold_line = (box, threshold, float(t[0]), float(t[-1]))
        if math.isfinite(threshold) and was != self._threshold_line:
            line = box.points(t[[0, -1]], np.full(2, threshold))
            rec.log("plots/precision/threshold", rr.LineStrips2D([line]))
            rec.log("plots/precision/threshold/label",
                    rr.Points2D(end_label(box, threshold), labels=["threshold"]))
        gate = self._gate if self._gate is not None else np.zeros(len(t), dtype=bool)
        floor = box.points(t[:1], np.array([box.lo]))[0, 1]
        gated = [np.array([[a, floor], [b, floor]], dtype=np.float32) for a, b in spans(t, gate)]
        rec.log("plots/precision/gated", rr.LineStrips2D.from_fields(
            strips=gated, labels=["robot waits"] * len(gated)))

    def _log_cursor(self, cursor: float) -> None:
        rep = self._rep
        if rep is None:
            return
        rr, rec, spec = self._rr, self.out, self._spec
        t = np.asarray(rep.t, dtype=float)
        n = int(np.clip(np.searchsorted(t, cursor), 0, len(t) - 1))
        if self._cursor is not None and self._cursor == (n, id(rep), cursor):
            return
        self._cursor = (n, id(rep), cursor)
        rec.log("world/cursor", rr.Points3D.from_fields(positions=spec.position(rep.mean[n:n + 1])))
        rec.log("cursor/importance", rr.Scalars(np.asarray(rep.importance[n], dtype=float)))
        rec.log("cursor/log10_precision", rr.Scalars(float(rep.log_precision[n]) / math.log(10)))
        if cursor != self._slider:
            self._slider = cursor
            height = PlotBox(*spec.time_range, 0.0, 1.0).height
            line = np.array([[cursor, 0.0], [cursor, -height]], dtype=np.float32)
            for path in ("plots/importance/slider", "plots/precision/slider"):
                rec.log(path, rr.LineStrips2D.from_fields(strips=[line]))

    def flush(self, wait: bool | None = None) -> None:
        """Push logged data to the file: ``wait=None`` blocks at most every
        :data:`RRD_FLUSH_INTERVAL` seconds (else rerun's batcher writes on its own tick)."""
        now = _time.monotonic()
        if wait is None:
            wait = now - self._last_flush >= RRD_FLUSH_INTERVAL
        if wait:
            self._columns.send()
            self._last_flush = now
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT)

    def close(self) -> None:
        """Log what :meth:`settle` holds, flush and finalize the file (writes the rrd footer)."""
        import rerun_bindings as bindings

        self.settle()
        self.rec.flush(timeout_sec=FLUSH_TIMEOUT)

        def finish() -> None:
            bindings.finalize_deferred_sinks(recording=self.rec.to_native())
            self.rec.disconnect()

        # A file writer that died on a full disk before Python saw an error blocks these for
        # ever, as in :meth:`abandon`: the same bounded wait, and the close fails loudly.
        if not self._within(finish, FLUSH_TIMEOUT):
            raise RuntimeError(f"session.rrd did not close within {FLUSH_TIMEOUT:g} s (its file "
                               "writer stopped, e.g. on a full disk); events.jsonl is complete")

    def _within(self, job: Any, timeout: float) -> bool:
        """Run ``job`` on a daemon thread for at most ``timeout`` s; re-raise its error. False if
        it did not return: rerun's exit handler, which would block the same way, is then
        unregistered (every other recording of this process is closed by its own recorder)."""
        errors: list[BaseException] = []

        def run() -> None:
            try:
                job()
            except BaseException as error:  # handed to the caller's thread
                errors.append(error)

        closer = threading.Thread(target=run, name="rerun-close", daemon=True)
        closer.start()
        closer.join(timeout)
        if closer.is_alive():
            self._rr.unregister_shutdown()
            return False
        if errors:
            raise errors[0]
        return True

    def abandon(self) -> None:
        """Stop after an error of the file (a full disk), without waiting on it for long.

        rerun-sdk 0.41's ``disconnect`` can block for ever once its file writer has died (seen
        with a write past the file-size limit), so it runs on a daemon thread that is given
        :data:`ABANDON_TIMEOUT` seconds. If it does not return, rerun's exit handler, which would
        block the same way, is unregistered: the file is already broken, and every other
        recording of this process is flushed and closed by its own recorder.
        """
        try:
            self.rec.flush(timeout_sec=1.0)
        except Exception:  # noqa: S110 - the error that broke the file was reported already
            pass
        try:
            closed = self._within(self.rec.disconnect, ABANDON_TIMEOUT)
        except Exception:  # noqa: S110 - as above: the file is already broken and reported
            closed = True
        if not closed:
            log.warning("the broken rerun recording did not close; leaving it (its events are safe)")


@functools.lru_cache(maxsize=8)
def _compact_steps(n: int) -> np.ndarray:
    """The steps of an ``n``-step trajectory logged at each event of a stream (read-only)."""
    steps = np.unique(np.linspace(0, n - 1, STREAM_TRAJECTORY_STEPS).astype(int))
    steps.setflags(write=False)
    return steps


def _ellipsoids(cov: np.ndarray, dims: tuple[int, ...] = (0, 1, 2),
                n_sigma: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes ``(N, 3)`` and quaternions ``(N, 4)`` (x, y, z, w) of the position block
    (output columns ``dims``) of covariances ``(N, D, D)``, zero padded to 3D."""
    dims = tuple(dims[:3])
    n = len(dims)
    block = np.zeros((cov.shape[0], 3, 3))
    block[:, :n, :n] = cov[:, dims][:, :, dims]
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
