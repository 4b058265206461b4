"""The per-event rows of a stream of events (a drag), sent to rerun as columns.

During a drag every event logs its log line, the moved frame's transform and the compact
trajectory. Logged one by one, that is three ``rr.log`` calls (and three ``set_time``) per event,
each building its Arrow arrays in Python: the most expensive part of recording a drag, and it ran
beside the drawing thread on the same two cores. :class:`StreamColumns` keeps those rows and sends
them with one ``send_columns`` per entity: the same rows on the same timelines (``event``,
``wall_time``, ``time`` = 0, as :meth:`RerunLogger._at` sets them), a fraction of the calls.

The logger sends the rows before anything else is logged at full detail (:meth:`RerunLogger.settle`,
the full outputs, an event that is not streamed, a blocking flush, close), so that within one event
the full outputs still come after the compact ones and win the viewer's latest-at.
"""

from __future__ import annotations

from typing import Any

import numpy as np

MAX_ROWS = 20
"""Events of a stream kept before they are sent (1 s of dragging at 20 Hz)."""


class StreamColumns:
    """Rows of ``events``, ``world/frames/<name>`` and ``world/gmr`` waiting to be sent.

    Parameters
    ----------
    rr : the ``rerun`` module;  out : the recording stream (or its GIL-yielding wrapper)
    """

    def __init__(self, rr: Any, out: Any) -> None:
        self._rr, self._out = rr, out
        self._events: list[tuple[int, float, str]] = []
        self._frames: dict[str, list[tuple[int, float, list[float], list[float]]]] = {}
        self._trajectories: list[tuple[int, float, np.ndarray]] = []

    def __len__(self) -> int:
        """Events held."""
        return len(self._events)

    @property
    def full(self) -> bool:
        return len(self._events) >= MAX_ROWS

    def add_event(self, seq: int, time: float, text: str) -> None:
        self._events.append((seq, time, text))

    def add_transform(self, seq: int, time: float, name: str, translation: list[float],
                      quaternion: list[float]) -> None:
        self._frames.setdefault(name, []).append((seq, time, translation, quaternion))

    def add_trajectory(self, seq: int, time: float, points: np.ndarray) -> None:
        """``points (n, 3)`` float32, the compact trajectory of event ``seq``."""
        self._trajectories.append((seq, time, points))

    def send(self) -> None:
        """Send every row held, one ``send_columns`` per entity, and forget them."""
        rr, out = self._rr, self._out
        made: dict[tuple, list[Any]] = {}  # the time columns, once per set of rows (usually one)
        if self._events:
            seqs, times, texts = zip(*self._events, strict=True)
            out.send_columns("events", indexes=self._indexes(seqs, times, made),
                             columns=rr.TextLog.columns(text=list(texts), level=["INFO"] * len(texts)))
        for name, rows in self._frames.items():
            seqs, times, translations, quaternions = zip(*rows, strict=True)
            out.send_columns(f"world/frames/{name}", indexes=self._indexes(seqs, times, made),
                             columns=rr.Transform3D.columns(translation=np.array(translations),
                                                            quaternion=np.array(quaternions)))
        if self._trajectories:
            seqs, times, strips = zip(*self._trajectories, strict=True)
            out.send_columns("world/gmr", indexes=self._indexes(seqs, times, made),
                             columns=rr.LineStrips3D.columns(strips=list(strips)))
        self._events, self._frames, self._trajectories = [], {}, []

    def _indexes(self, seqs: tuple[int, ...], times: tuple[float, ...], made: dict) -> list[Any]:
        key = (seqs, times)
        if key not in made:
            rr = self._rr
            made[key] = [
                rr.TimeColumn("event", sequence=np.array(seqs, dtype=np.int64)),
                rr.TimeColumn("wall_time", timestamp=np.array(times, dtype=float)),
                rr.TimeColumn("time", duration=np.zeros(len(seqs))),
            ]
        return made[key]
