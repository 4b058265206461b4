"""Latency of the workbench: from a pose change to all updated outputs sent to the browser.

A real viser server on 127.0.0.1 and a real websocket client (what a browser tab does). Each drag
is a ``TransformControlsUpdateMessage`` sent by the client, paced like the browser (every 50 ms);
its latency is the time until the client has received the render batch that reflects that pose
(a sentinel is the last message of every render batch, so everything before it was sent too).
Scenarios: idle, during background refits (the Refit button pressed again whenever the previous
fit finished), and the same two with session recording (``workbench.recording``) if available.
Also the in-process time of the plain drag handler (Session update + render, no network).

Run: ``.venv/bin/python benchmarks/bench_latency.py [--drags 200] [--data02 PATH]``. The
bundled dust set (K=6, P=4 frames, T=200 steps; target: p95 < 30 ms on a 2-core machine), then
pbdlib's Data02.mat (K=3, P=2, T=200; ``../shared/data/pbdlib/Data02.mat`` beside the repo by
default), idle and during background refits.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from workbench.server import WorkbenchApp, geometry
from workbench.server.wsclient import ViserWebsocketClient, decode_batch
from workbench.session import Session

ROOT = Path(__file__).resolve().parents[1]
DATA02 = ROOT.parent / "shared" / "data" / "pbdlib" / "Data02.mat"
PERIOD = 0.05  # the browser sends gizmo updates at most every 50 ms


def percentiles(values: list[float]) -> str:
    ms = np.asarray(values) * 1e3
    return (
        f"p50 {np.percentile(ms, 50):6.1f} ms   p95 {np.percentile(ms, 95):6.1f} ms   "
        f"max {ms.max():6.1f} ms   mean {ms.mean():6.1f} ms   (n={len(ms)})"
    )


class Probe:
    """Marks every render batch with the pose it drew and times when the client receives it."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.received: dict[str, float] = {}

    def on_frame(self, now: float, frame: bytes) -> None:
        batch = decode_batch(frame)
        found = []
        for message in batch["messages"]:
            if message.get("type") == "GuiUpdateMessage":
                content = str(message.get("updates", {}).get("_markdown", ""))
                match = re.search(r"bench-sentinel x=(\S+)", content)
                if match:
                    found.append(match.group(1))
        if found:
            with self.cond:
                for key in found:
                    self.received.setdefault(key, now)
                self.cond.notify_all()

    def wait(self, key: str, timeout: float = 10.0) -> float:
        with self.cond:
            if not self.cond.wait_for(lambda: key in self.received, timeout):
                raise TimeoutError(f"no render batch for pose {key} within {timeout} s")
            return self.received[key]


def start_refitting(view: Any, stop: threading.Event, refits: list[int]) -> threading.Thread:
    """A thread that refits K again and again from scratch (cache off), alternating reg, so the
    model keeps its K while a fit runs in the background; ``refits[0]`` counts the finished ones."""
    settings = view.session.settings
    regs = (2 * settings["reg"], settings["reg"])

    def keep_refitting() -> None:
        i = 0
        while not stop.is_set():
            if not view.busy:
                if view.session.settings["reg"] == regs[i % 2]:
                    refits[0] += 1
                    i += 1
                view.model.reg_field.text.value = f"{regs[i % 2]:g}"  # typed; Refit applies it
                view.model.refit_button.value = True  # press Refit (runs in the background)
            time.sleep(0.01)

    thread = threading.Thread(target=keep_refitting, daemon=True)
    thread.start()
    while not view.busy:
        time.sleep(0.001)
    return thread


def drag_back_and_forth(
    client: Any, probe: Probe, name: str, owner: str, xs: np.ndarray, y: float, yaw: float
) -> list[float]:
    """Send a gizmo update for each x of ``xs`` every :data:`PERIOD`; each one's latency (s)."""
    latencies = []
    next_send = time.perf_counter()
    for x in xs:
        now = time.perf_counter()
        if now < next_send:
            time.sleep(next_send - now)
        sent = time.perf_counter()
        client.send(
            {
                "type": "TransformControlsUpdateMessage", "name": name, "owner": owner,
                "position": [float(x), y, 0.0], "wxyz": list(geometry.yaw_to_wxyz(yaw)),
            }
        )
        latencies.append(probe.wait(f"{x:.6f}") - sent)
        next_send = sent + PERIOD
    return latencies


def run_scenario(
    drags: int, *, refit: bool, record_dir: str | None, label: str, dataset: str | None = None
) -> dict[str, float]:
    hook = None
    if record_dir is not None:
        from workbench.commands.serve import recording_hook

        hook = recording_hook(record_dir)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = WorkbenchApp(server, lambda: Session(dataset=dataset, use_cache=not refit),
                       on_session=hook, fit_in_subprocess=True)
    probe = Probe()
    client = ViserWebsocketClient(server.get_port(), decode=False, on_frame=probe.on_frame)
    (view,) = app.wait_for_views(1)
    view.wait_idle()
    sentinel = view.client.gui.add_markdown("", visible=False)
    task = view.session.task
    frame = next((n for n in task.movable_frames if task.frame(n).glyph == "dust_area"),
                 task.movable_frames[0])  # dust_1 for the dust task
    x_home, y_home, yaw = task.default_poses[frame]
    (x0, x1), _ = task.workspace
    view.on_rendered.append(lambda v: setattr(
        sentinel, "content", f"bench-sentinel x={v.session.poses[frame][0]:.6f}"))
    owner = str(view.client.client_id)
    stop, refits = threading.Event(), [0]
    refitter = start_refitting(view, stop, refits) if refit else None
    name = f"/frames/{frame}"
    client.send({"type": "TransformControlsDragStartMessage", "name": name, "owner": owner})
    # Back and forth around the frame's default pose, over an eighth of the workspace's width.
    span = 0.125 * (x1 - x0)
    xs = x_home + span * np.sin(np.linspace(0.0, 6 * np.pi, drags)) + 1e-5 * np.arange(drags)
    latencies = drag_back_and_forth(client, probe, name, owner, xs, y_home, yaw)
    stop.set()
    if refitter is not None:
        refitter.join()
    client.send({"type": "TransformControlsDragEndMessage", "name": name, "owner": owner})
    view.wait_idle(60)
    # The in-process drag handler (Session update + render), for comparison.
    direct = []
    for x in xs[: min(drags, 100)]:
        start = time.perf_counter()
        view.handle_drag(frame, (float(x) + 0.01 * span, y_home, 0.0), geometry.yaw_to_wxyz(yaw))
        direct.append(time.perf_counter() - start)
    client.close()
    app.close()
    server.stop()
    extra = f"   refits completed during the drags: {refits[0]}" if refit else ""
    print(f"{label:<40} {percentiles(latencies)}{extra}")
    print(f"{'  in-process drag handler':<40} {percentiles(direct)}")
    return {"p50": float(np.percentile(latencies, 50)), "p95": float(np.percentile(latencies, 95))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drags", type=int, default=200)
    parser.add_argument("--data02", default=str(DATA02), help="pbdlib's Data02.mat")
    args = parser.parse_args(argv)
    print(f"workbench drag latency, {args.drags} drags paced at {PERIOD * 1e3:.0f} ms, "
          f"{os.cpu_count()} CPUs")
    print("dust task: K=6, P=4, T=200")
    Session()  # warm the model cache and imports
    run_scenario(args.drags, refit=False, record_dir=None, label="idle")
    run_scenario(args.drags, refit=True, record_dir=None, label="during background refits")
    with tempfile.TemporaryDirectory() as folder:
        run_scenario(args.drags, refit=False, record_dir=folder, label="recording, idle")
        run_scenario(args.drags, refit=True, record_dir=folder,
                     label="recording, during background refits")
    if not os.path.isfile(args.data02):
        print(f"no Data02.mat at {args.data02}: the Data02 scenarios are skipped (--data02 PATH)")
        return 0
    data02 = Session(dataset=args.data02)
    print(f"Data02.mat: K={data02.settings['n_components']}, P={len(data02.frame_names)}, "
          f"T={len(data02.t)}")
    run_scenario(args.drags, refit=False, record_dir=None, label="Data02, idle", dataset=args.data02)
    run_scenario(args.drags, refit=True, record_dir=None, label="Data02, during background refits",
                 dataset=args.data02)
    return 0


if __name__ == "__main__":
    sys.exit(main())
