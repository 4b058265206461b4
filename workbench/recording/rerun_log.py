"""The rerun side of a recording: ``session.rrd`` written from :class:`Snapshot` s, its layout."""

from __future__ import annotations

import json
import math
import time as _time
from pathlib import Path
from typing import Any

import numpy as np

from workbench.io import to_json
from workbench.recording.robot_log import log_execution
from workbench.recording.snapshot import Snapshot, positions
from workbench.tasks.dust import FRAME_COLORS, TABLE_HEIGHT

RRD_FILE = "session.rrd"
RRD_FLUSH_INTERVAL = 0.2
"""Seconds between blocking flushes of the rerun stream (a flush is started after every batch)."""
TUBE_ELLIPSOIDS = 50
"""Ellipsoids (1 sigma of the position covariance) logged along the flow tube per reproduction."""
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
        colors = [FRAME_COLORS[n] for n in names]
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
        rec.log("events", rr.TextLog(f"{text} {json.dumps(to_json(snap.args))}", level="INFO"))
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
        if snap.execution is not None:
            log_execution(rr, rec, snap.execution, snap.seq, snap.time)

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
        z = float(TABLE_HEIGHT)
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
        pos = positions(mean)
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
        point = positions(mean[None])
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
