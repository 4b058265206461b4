"""Size of a recording per second of dragging, live and replayed, and the time a replay takes.

A real viser server on 127.0.0.1 (the workbench app, recording on, as ``workbench serve`` runs it)
and the headless websocket client (what a browser tab sends) dragging a frame at 20 Hz. Prints the
growth of ``session.rrd`` (KiB per second of dragging), that ``events.jsonl`` holds every drag,
then replays the session with ``--rrd`` (every event at full detail) and prints that recording's
KiB/s and the replay time, extrapolated to an hour-long session of continuous dragging.

Run: ``.venv/bin/python benchmarks/bench_recording_size.py [--seconds 30] [--rate 20]``.
Target: the live recording grows by at most 100 KiB/s (goal 30 KiB/s).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import viser

from workbench import recording
from workbench.commands.serve import recording_hook
from workbench.server import WorkbenchApp, geometry
from workbench.server.wsclient import ViserWebsocketClient
from workbench.session import Session

FRAME = "dust_1"


def drag(seconds: float, rate: float, sessions_dir: Path) -> tuple[Path, int, float, int, int, int]:
    """Drag ``FRAME`` for ``seconds`` at ``rate`` Hz through a real server and websocket.

    Returns (session folder, drag messages sent, drag seconds, rrd bytes before, rrd bytes after,
    events the Session accepted).
    """
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = WorkbenchApp(server, lambda: Session(n_components=6), on_session=recording_hook(
        str(sessions_dir)), fit_in_subprocess=False)
    client = ViserWebsocketClient(server.get_port())
    (view,) = app.wait_for_views(1)
    view.wait_idle()
    folder = next(p for p in sessions_dir.iterdir() if p.is_dir())
    rrd = folder / recording.RRD_FILE
    recording.wait_recording(view.session)
    before = rrd.stat().st_size
    name, owner = f"/frames/{FRAME}", str(view.client.client_id)
    client.send({"type": "TransformControlsDragStartMessage", "name": name, "owner": owner})
    n = int(seconds * rate)
    xs = 0.55 + 0.12 * np.sin(np.linspace(0.0, 4 * np.pi, n))
    ys = 0.25 + 0.08 * np.cos(np.linspace(0.0, 3 * np.pi, n))
    start = next_send = time.perf_counter()
    for x, y in zip(xs, ys, strict=True):
        time.sleep(max(0.0, next_send - time.perf_counter()))
        client.send({
            "type": "TransformControlsUpdateMessage", "name": name, "owner": owner,
            "position": [float(x), float(y), 0.0], "wxyz": list(geometry.yaw_to_wxyz(0.4)),
        })
        next_send += 1.0 / rate
    client.send({"type": "TransformControlsDragEndMessage", "name": name, "owner": owner})
    elapsed = time.perf_counter() - start
    view.wait_idle(60)
    time.sleep(0.5)  # the last updates reach the session
    recording.wait_recording(view.session)
    after = rrd.stat().st_size
    accepted = len(view.session.events)
    client.close()
    app.close()  # closes the recorder (footer); a disconnect may be closing it meanwhile
    server.stop()
    deadline = time.monotonic() + 30
    while not recording.read_events(folder).complete and time.monotonic() < deadline:
        time.sleep(0.1)
    return folder, n, elapsed, before, after, accepted


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--rate", type=float, default=20.0, help="drag messages per second")
    args = parser.parse_args(argv)
    Session(n_components=6)  # warm the model cache
    with tempfile.TemporaryDirectory() as tmp:
        sessions_dir = Path(tmp) / "sessions"
        folder, sent, elapsed, before, after, accepted = drag(args.seconds, args.rate, sessions_dir)
        log = recording.read_events(folder)
        moves = sum(1 for _, e in log.events if e["name"] == "move_frame")
        live = (after - before) / 1024 / elapsed
        complete = "complete" if len(log.events) == accepted and log.complete else "INCOMPLETE"
        print(f"dragged {FRAME} for {elapsed:.1f} s at {args.rate:g} Hz: {sent} messages sent, "
              f"{accepted} events accepted by the session (the view coalesces updates that "
              f"arrive while it renders), {len(log.events)} in events.jsonl ({moves} move_frame; "
              f"{(folder / recording.EVENTS_FILE).stat().st_size / 1024:.0f} KiB, {complete})")
        print(f"live session.rrd:      {live:7.1f} KiB/s of dragging "
              f"({(after - before) / 1024:.0f} KiB over the drag, {after / 1024:.0f} KiB in all)")
        out = Path(tmp) / "replay.rrd"
        start = time.perf_counter()
        recording.replay(folder, rrd=out)
        took = time.perf_counter() - start
        replayed = out.stat().st_size
        # the replayed file also holds the start state: subtract it as for the live one
        full = (replayed - before) / 1024 / elapsed
        print(f"replayed (--rrd) .rrd: {full:7.1f} KiB/s of dragging ({replayed / 1024:.0f} KiB)")
        per_event = took / max(1, len(log.events))
        hour = per_event * args.rate * 3600
        print(f"replay took {took:.1f} s for {len(log.events)} events ({1e3 * per_event:.1f} ms "
              f"per event); extrapolated to one hour of continuous dragging at {args.rate:g} Hz "
              f"({int(args.rate * 3600)} events): {hour / 60:.1f} min, "
              f"{full * 3600 / 1024:.0f} MiB replayed vs {live * 3600 / 1024:.0f} MiB live")
    return 0


if __name__ == "__main__":
    sys.exit(main())
