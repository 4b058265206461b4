"""Many tabs on one server: drag-to-redraw latency of one tab against eight, side by side.

Each scenario starts a real ``workbench serve`` (recording every tab's session into a temporary
folder) and connects headless websocket tabs (:mod:`workbench.server.load`: what a browser tab
sends), each dragging a frame's gizmo at 20 Hz like a browser (a gizmo update every 50 ms).
A drag's latency runs from its send to the arrival of the render batch that shows it (or a later
drag of the same tab). After the drags, the server is stopped with Ctrl-C (SIGINT); the exit
code, its stderr (tracebacks) and the recorded sessions (a footer and the tab's drags in each
``events.jsonl``) are checked and printed.

Run: ``.venv/bin/python benchmarks/bench_tabs.py [--tabs 8] [--seconds 10] [--repeat 3] [--workers N]``
(the two scenarios alternate ``--repeat`` times; the summary gives the median of the runs and their
spread: the p95 ratio of each pair, and the server's CPU per drag sent and per drawn drag).
``--profile DIR`` runs the server under py-spy (``pip install py-spy``) and writes one
flamegraph per scenario there; with ``--profile-format txt``, collapsed stacks instead, and the
drag's phases in ms per drawn drag are printed (``profile_table.py``).
Target (issue: many tabs): p95 of eight tabs at most 4x (goal 2x)
that of a lone tab, every drag answered, every session recorded, exit code 0.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from profile_table import format_table, phase_table, read_stacks

from workbench.server.load import DraggingTab, drag_together, summary

FRAMES = ("dust_1", "dust_2", "dust_pan")


class Server:
    """``workbench serve`` in its own process group, its output read by threads."""

    def __init__(self, sessions: Path, extra: list[str], floor: bool = False) -> None:
        program = [str(Path(__file__).with_name("serve_floor.py"))] if floor else ["-m", "workbench"]
        command = [sys.executable, *program, "serve", "--port", "0",
                   "--sessions-dir", str(sessions), *extra]
        self.process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
        )
        self.err: list[str] = []
        lines: queue.Queue[str | None] = queue.Queue()
        self._threads = [
            threading.Thread(target=self._pump, args=(self.process.stdout, lines), daemon=True),
            threading.Thread(target=self._pump, args=(self.process.stderr, self.err), daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        self.port = self._wait_for_port(lines)

    def profile(self, out: Path, seconds: float, rate: int = 100) -> subprocess.Popen:
        """Start py-spy on the server for ``seconds``: samples of the threads holding the GIL
        (what keeps the others waiting), a flamegraph (``.svg``) or collapsed stacks (``.txt``)."""
        py_spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
        raw = ["-f", "raw"] if out.suffix == ".txt" else []
        return subprocess.Popen(
            [py_spy, "record", "--pid", str(self.process.pid), "--gil", "--nonblocking",
             "-r", str(rate), "-d", str(int(seconds)), *raw, "-o", str(out)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )

    @staticmethod
    def _pump(stream, into) -> None:
        for line in stream:
            into.put(line) if isinstance(into, queue.Queue) else into.append(line)
        if isinstance(into, queue.Queue):
            into.put(None)

    def _wait_for_port(self, lines: queue.Queue) -> int:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            if line is None:
                break
            match = re.search(r"serving on http://127\.0\.0\.1:(\d+)", line)
            if match:
                return int(match.group(1))
        self.process.kill()
        raise RuntimeError("workbench serve did not start: " + "".join(self.err))

    def stop(self) -> tuple[int, str]:
        os.killpg(self.process.pid, signal.SIGINT)
        try:
            code = self.process.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            code = self.process.wait()
        for thread in self._threads:
            thread.join(5)
        return code, "".join(self.err)


def process_tree(pid: int) -> list[int]:
    """``pid`` and its descendants (the workers of ``--workers N`` and the fit processes)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    tree, todo = [], [pid]
    while todo:
        tree.append(todo.pop())
        todo.extend(children.get(tree[-1], []))
    return tree


def thread_cpu(pid: int) -> dict[str, tuple[str, float]]:
    """CPU seconds (user + system) of each thread of process ``pid`` and its descendants:
    {pid/tid: (thread name, seconds)}."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for process in process_tree(pid):
        for task in Path(f"/proc/{process}/task").glob("*"):
            try:
                name = (task / "comm").read_text().strip()
                fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:  # the thread ended meanwhile
                continue
            out[f"{process}/{task.name}"] = (name, (int(fields[11]) + int(fields[12])) / tick)
    return out


def _spent(before: dict, after: dict):
    """``(pid/tid, thread name, CPU seconds)`` of each thread between two :func:`thread_cpu`
    readings (a thread started meanwhile counts from 0)."""
    for tid, (name, seconds) in after.items():
        yield tid, name, seconds - before.get(tid, (name, 0.0))[1]


def cpu_by_thread(before: dict, after: dict) -> dict[str, float]:
    """CPU seconds spent between two :func:`thread_cpu` readings, summed per thread name."""
    spent: dict[str, float] = {}
    for _, name, seconds in _spent(before, after):
        spent[name] = spent.get(name, 0.0) + seconds
    return spent


def cpu_of_process(before: dict, after: dict, pid: int) -> float:
    """CPU seconds that process ``pid`` itself (not its children) spent between two readings."""
    return sum(seconds for tid, _, seconds in _spent(before, after) if tid.startswith(f"{pid}/"))


def recorded_sessions(sessions: Path) -> int:
    """Sessions closed cleanly (a footer) that hold at least one drag."""
    count = 0
    for events in sessions.glob("*/events.jsonl"):
        lines = [json.loads(line) for line in events.read_text().splitlines() if line.strip()]
        moved = any(line.get("name") == "move_frame" for line in lines)
        count += bool(lines) and lines[-1].get("kind") == "footer" and moved
    return count


def run_scenario(n_tabs: int, seconds: float, extra: list[str], profile: Path | None,
                 profile_rate: int = 100, floor: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        sessions = Path(folder) / "sessions"
        server = Server(sessions, extra, floor)
        try:
            tabs = [DraggingTab(server.port, FRAMES[i % len(FRAMES)]) for i in range(n_tabs)]
            time.sleep(1.0)  # let every tab's first render settle
            spy = None if profile is None else server.profile(profile, seconds, profile_rate)
            cpu_before = thread_cpu(server.process.pid)
            clients_before = time.process_time()
            results = drag_together(tabs, seconds, seed=n_tabs)
            clients_cpu = time.process_time() - clients_before
            cpu_after = thread_cpu(server.process.pid)
            cpu = cpu_by_thread(cpu_before, cpu_after)
            front = cpu_of_process(cpu_before, cpu_after, server.process.pid)
            if spy is not None:
                spy.wait(30)
            for tab in tabs:
                tab.close()
        finally:
            time.sleep(0.5)  # the server notices the closed tabs and stops their recorders
            code, err = server.stop()
        row = summary(results)
        row["cpu"] = cpu
        row["clients_cpu"] = clients_cpu
        row["front_cpu"] = front
        row["workers"] = bool(extra)
        row["seconds"] = seconds
        row.update(
            tabs=n_tabs, sessions=recorded_sessions(sessions), code=code,
            tracebacks=err.count("Traceback"),
            disconnected=sum(r.disconnected for r in results),
        )
        if row["tracebacks"]:
            print(err, file=sys.stderr)
        return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tabs", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=None,
                        help="pass --workers N to workbench serve")
    parser.add_argument("--profile", type=Path, default=None,
                        help="record py-spy flamegraphs of the server into this folder")
    parser.add_argument("--repeat", type=int, default=3,
                        help="alternate the two scenarios this many times (ratios per pair)")
    parser.add_argument("--profile-format", choices=("svg", "txt"), default="svg",
                        help="flamegraph (svg) or collapsed stacks (txt)")
    parser.add_argument("--profile-rate", type=int, default=100, help="py-spy samples per second")
    parser.add_argument("--floor", action="store_true",
                        help="serve with benchmarks/serve_floor.py: no model work, no drawing but the "
                        "pose fields (the CPU floor of a recorded drag)")
    args = parser.parse_args(argv)
    extra = [] if args.workers is None else ["--workers", str(args.workers)]
    if args.profile is not None:
        args.profile.mkdir(parents=True, exist_ok=True)
    what = "benchmarks/serve_floor.py (no model work, fields only)" if args.floor else "workbench serve"
    print(f"{what} with recording, tabs dragging at 20 Hz for {args.seconds:g} s, "
          f"{os.cpu_count()} CPUs{'' if not extra else ', ' + ' '.join(extra)}, load average "
          f"{' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    header = (f"{'tabs':>4} {'sent':>6} {'answered':>8} {'p50 ms':>8} {'p95 ms':>8} "
              f"{'max ms':>8} {'sessions':>8} {'exit':>4} {'tracebacks':>10}")
    print(header)
    rows = []
    for _ in range(args.repeat):  # alternate, so that a change in the machine's load hits both
        for n in (1, args.tabs):
            profile = None
            if args.profile is not None:
                profile = args.profile / f"tabs-{n}-{len(rows)}.{args.profile_format}"
            row = run_scenario(n, args.seconds, extra, profile, args.profile_rate, args.floor)
            rows.append(row)
            print_row(row)
            if profile is not None and profile.suffix == ".txt" and profile.exists():
                print(f"     per drawn drag, by phase ({profile.name}):")
                stacks = read_stacks(profile)
                print(format_table(phase_table(stacks), row["drawn"], args.profile_rate))
    print_summary(rows, args.tabs)
    print(f"load average after: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    ok = all(r["answered"] == r["sent"] and r["sessions"] == r["tabs"] and r["code"] == 0
             and not r["tracebacks"] for r in rows)
    return 0 if ok else 1


def spread(values: list[float], unit: str = "", digits: int = 1, prefix: str = "") -> str:
    """``median (min-max over the n runs)`` of ``values``."""
    def text(value: float) -> str:
        return f"{prefix}{value:.{digits}f}{unit}"

    return (f"{text(statistics.median(values))} ({text(min(values))}-{text(max(values))} over "
            f"{len(values)} run{'s' if len(values) > 1 else ''})")


def cpu_per_drag(row: dict) -> float:
    """The server's CPU (every thread of it and its workers) per drag sent, ms."""
    return sum(row["cpu"].values()) / row["sent"] * 1e3


def cpu_per_drawn(row: dict) -> float:
    """The server's CPU per drawn drag (a render that answered a new drag; a busy server draws
    fewer than it is sent, a drag overtaken by the tab's next one is not drawn), ms."""
    return sum(row["cpu"].values()) / max(row["drawn"], 1.0) * 1e3


def print_summary(rows: list[dict], n_tabs: int) -> None:
    """The p95 ratio of each pair of runs, the median of the runs and their spread, the CPU per
    drag of each scenario."""
    ones = [r for r in rows if r["tabs"] == 1]
    manys = [r for r in rows if r["tabs"] == n_tabs]
    ratios = [m["p95"] / o["p95"] for o, m in zip(ones, manys, strict=True)]
    p50s = [m["p50"] / o["p50"] for o, m in zip(ones, manys, strict=True)]
    print(f"p95 {n_tabs} tabs / 1 tab: " + ", ".join(f"x{r:.1f}" for r in ratios)
          + f"; median {spread(ratios, prefix='x')} (target <= 4, goal 2); p50 ratio median "
          f"{spread(p50s, prefix='x')}")
    for n, scenario in ((1, ones), (n_tabs, manys)):
        print(f"{n} tab{'s' if n > 1 else ''}: p95 {spread([r['p95'] for r in scenario], ' ms')}, "
              f"server CPU per drag {spread([cpu_per_drag(r) for r in scenario], ' ms', 2)}, "
              f"per drawn drag {spread([cpu_per_drawn(r) for r in scenario], ' ms', 2)}")


def print_row(row: dict) -> None:
    n = row["tabs"]
    print(f"{n:>4} {row['sent']:>6.0f} {row['answered']:>8.0f} {row['p50']:>8.1f} "
          f"{row['p95']:>8.1f} {row['max']:>8.1f} {row['sessions']:>5}/{n:<2} "
          f"{row['code']:>4} {row['tracebacks']:>10}", flush=True)
    cpu = row["cpu"]
    busiest = sorted(cpu.items(), key=lambda item: -item[1])[:4]
    print(f"     server CPU {cpu_per_drag(row):.1f} ms per drag, {cpu_per_drawn(row):.1f} ms per drawn "
          f"drag ({row['drawn']:.0f} drawn); by thread: "
          + ", ".join(f"{name} {seconds:.2f} s" for name, seconds in busiest))
    # the tabs run in this process, on the same cores: a busy machine, not only a busy server
    # with --workers the front process only forwards bytes; without, it is the server
    front = f" (front {row['front_cpu'] / row['seconds']:.2f})" if row["workers"] else ""
    print(f"     machine: server {sum(cpu.values()) / row['seconds']:.2f} CPUs{front}, the tabs (this "
          f"process) {row['clients_cpu'] / row['seconds']:.2f} CPUs")


if __name__ == "__main__":
    sys.exit(main())
