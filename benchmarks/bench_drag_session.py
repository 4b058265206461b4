"""CPU per drag in the Session and the recorder, without the browser: one frame moved, then the
reproduction read (what a view reads first), without and with recording.

    python benchmarks/bench_drag_session.py [--drags 150] [--rounds 5] [--rate 30]

Per drag, median of the rounds (spread in brackets), CPU milliseconds:
- ``drag``: the calling thread (``move_frame`` + ``session.reproduction``; with recording also the
  recorder's event handler: event line, snapshot), ``time.thread_time`` around each drag (not
  the waits between drags);
- ``reproduce``: of which inside ``TPGMM.reproduce`` (the GMR numerics, not the Session's);
  ``session``: the rest (the drag's cost outside the model's numerics);
- ``log thread``: the shared rerun logging thread (its ``serve`` calls, ``thread_time``), caught
  up at the end of each round (``wait_recording``);
- ``process``: the whole process's CPU over the round (``time.process_time``: every thread,
  rerun's own writer threads included, and the waits' own cost, about 0.05 ms each).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from workbench import recording
from workbench.model.tpgmm import TPGMM
from workbench.recording.recorder import recorder_for
from workbench.session import Session

_REPRODUCE_CPU = [0.0]


def _count_reproduce() -> None:
    """Wrap ``TPGMM.reproduce`` to add its thread CPU to ``_REPRODUCE_CPU``."""
    original = TPGMM.reproduce

    def timed(self, *args, **kwargs):
        start = time.thread_time()
        try:
            return original(self, *args, **kwargs)
        finally:
            _REPRODUCE_CPU[0] += time.thread_time() - start

    TPGMM.reproduce = timed


def _drags(session: Session, n: int, rate: float, offset: int) -> float:
    """``n`` drags at ``rate`` per second; the calling thread's CPU seconds in them (not in the
    waits between them)."""
    period = 1.0 / rate if rate > 0 else 0.0
    next_start = time.perf_counter()
    cpu = 0.0
    for i in range(n):
        k = offset + i
        start = time.thread_time()
        session.move_frame("dust_1", x=0.40 + 0.2 * (k % 50) / 50, y=-0.1 + 0.001 * (k % 7),
                           yaw=0.01 * (k % 11))
        session.reproduction  # noqa: B018 - what the view reads after each event
        cpu += time.thread_time() - start
        next_start += period
        time.sleep(max(0.0, next_start - time.perf_counter()))
    return cpu


def _round(session: Session, n: int, rate: float, offset: int, log_cpu: list[float] | None) -> dict:
    _REPRODUCE_CPU[0] = 0.0
    if log_cpu is not None:
        log_cpu[0] = 0.0
    process = time.process_time()
    drag = _drags(session, n, rate, offset)
    if log_cpu is not None:
        recording.wait_recording(session)
    row = {"drag": drag, "reproduce": _REPRODUCE_CPU[0], "session": drag - _REPRODUCE_CPU[0],
           "process": time.process_time() - process}
    if log_cpu is not None:
        row["log thread"] = log_cpu[0]
    return {key: 1e3 * value / n for key, value in row.items()}


def _timed_serve(session: Session) -> list[float]:
    """Time the recorder's ``serve`` (called on the log thread) in thread CPU."""
    recorder = recorder_for(session)
    serve, total = recorder.serve, [0.0]

    def timed() -> bool:
        start = time.thread_time()
        try:
            return serve()
        finally:
            total[0] += time.thread_time() - start

    recorder.serve = timed
    return total


def _print(label: str, rows: list[dict]) -> None:
    parts = []
    for key in rows[0]:
        values = [row[key] for row in rows]
        parts.append(f"{key} {statistics.median(values):.3f} ({min(values):.3f}-{max(values):.3f})")
    print(f"{label:16s} " + ", ".join(parts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drags", type=int, default=150)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--rate", type=float, default=30.0, help="drags per second (0: back to back)")
    args = parser.parse_args()
    _count_reproduce()
    session = Session()
    _drags(session, 30, 0.0, 0)  # warm up
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{args.drags} drags of one dust frame at {args.rate:g}/s, each + session.reproduction; "
          f"CPU ms per drag, median of {args.rounds} rounds (min-max)")
    plain = [_round(session, args.drags, args.rate, r * args.drags, None) for r in range(args.rounds)]
    _print("no recording", plain)
    with tempfile.TemporaryDirectory() as tmp:
        recording.record(session, sessions_dir=Path(tmp))
        log_cpu = _timed_serve(session)
        _drags(session, 30, 0.0, 0)  # warm up
        recording.wait_recording(session)
        recorded = [_round(session, args.drags, args.rate, r * args.drags, log_cpu)
                    for r in range(args.rounds)]
        recording.stop_recording(session)
    _print("recording", recorded)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
