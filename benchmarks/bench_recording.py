"""Cost of recording per Session event: move_frame latency without a recorder, with the threaded
recorder (default) and with synchronous rerun logging; and the time for the background logger to
catch up. Prints milliseconds per event.

    .venv/bin/python benchmarks/bench_recording.py [--events 200]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from workbench import recording
from workbench.io import save_dataset
from workbench.session import Session
from workbench.tasks.dust import generate_dataset


def _drag(session: Session, n: int, rate: float = 0.0) -> list[float]:
    """``n`` move_frame calls like a mouse drag (``rate`` events/s, 0 = back to back); each
    followed by what a view reads. Returns the latency of each."""
    out = []
    period = 1.0 / rate if rate > 0 else 0.0
    next_start = time.perf_counter()
    for i in range(n):
        start = time.perf_counter()
        session.move_frame("dust_1", x=0.40 + 0.2 * (i % 50) / 50, y=-0.1 + 0.001 * (i % 7))
        session.reproduction  # noqa: B018 - the server reads the outputs after each event
        session.confidence_gate  # noqa: B018
        out.append(time.perf_counter() - start)
        next_start += period
        time.sleep(max(0.0, next_start - time.perf_counter()))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=200)
    parser.add_argument("--rate", type=float, default=30.0, help="drag events per second (0: no pause)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = save_dataset(Path(tmp) / "dust.npz", generate_dataset(6, seed=0))
        session = Session(dataset=path)
        _drag(session, 20)  # warm up
        base = _drag(session, args.events, args.rate)
        rows = [("no recorder", base, 0.0)]
        modes = (
            ("events.jsonl only (rrd=False)", False, True),
            ("recorder, threaded (default)", True, True),
            ("recorder, synchronous", True, False),
        )
        for label, rrd, threaded in modes:
            folder = recording.record(session, Path(tmp) / "sessions", rrd=rrd, threaded=threaded)
            times = _drag(session, args.events, args.rate)
            start = time.perf_counter()
            recording.wait_recording(folder)
            catch_up = time.perf_counter() - start
            recording.stop_recording(folder)
            path = folder / (recording.RRD_FILE if rrd else recording.EVENTS_FILE)
            size = path.stat().st_size / args.events / 1e3
            rows.append((f"{label} ({size:.1f} kB/event)", times, catch_up))
        rate = f"{args.rate:g}/s" if args.rate > 0 else "back to back"
        print(f"{args.events} move_frame events at {rate} (+ reproduction + gate read), ms per event")
        print(f"{'':44s} {'median':>8s} {'p95':>8s} {'extra':>8s} {'catch-up':>9s}")
        median0 = statistics.median(base)
        for label, times, catch_up in rows:
            ordered = sorted(times)
            median = statistics.median(times)
            p95 = ordered[int(0.95 * len(ordered)) - 1]
            print(f"{label:44s} {1e3 * median:8.2f} {1e3 * p95:8.2f} "
                  f"{1e3 * (median - median0):8.2f} {1e3 * catch_up:8.1f}ms")


if __name__ == "__main__":
    main()
