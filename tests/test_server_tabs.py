"""Many tabs on one ``workbench serve`` (the short version of ``benchmarks/bench_tabs.py``): four
headless tabs drag at 20 Hz for a few seconds; every drag is answered by a redraw, every tab's
session is recorded with its last pose, the server exits cleanly without a traceback. No timing
is asserted."""

from __future__ import annotations

import json
import os
import signal
from collections import Counter
from pathlib import Path

from test_server_cli import Served

from workbench.cli import main
from workbench.server.load import DraggingTab, drag_together

FRAMES = ("dust_1", "dust_2", "dust_pan", "dust_1")


def test_four_tabs_dragging_are_all_answered_and_recorded(tmp_path: Path) -> None:
    served = Served("--sessions-dir", "recorded", "-k", "4", cwd=tmp_path)
    tabs: list[DraggingTab] = []
    try:
        tabs = [DraggingTab(served.port, frame) for frame in FRAMES]
        results = drag_together(tabs, seconds=3.0, rate=20.0, seed=4, settle=60.0)
    finally:
        for tab in tabs:
            tab.close()
        code, _out, err = served.stop(signal.SIGINT, group=True)
    assert code == 0, err
    assert "Traceback" not in err, err
    for frame, result in zip(FRAMES, results, strict=True):
        assert not result.disconnected, frame
        assert result.sent == 60
        assert result.answered == result.sent, f"{frame}: {result.sent - result.answered} unanswered"

    folders = sorted((tmp_path / "recorded").iterdir())
    assert len(folders) == len(FRAMES)
    last_poses = Counter()
    for folder in folders:
        lines = [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]
        assert lines[0]["kind"] == "header" and lines[-1]["kind"] == "footer", folder.name
        moves = [line["args"] for line in lines if line.get("name") == "move_frame"]
        assert moves, folder.name
        last_poses[(moves[-1]["name"], round(moves[-1]["x"], 4))] += 1
    # Each session ends at its tab's last drag (a drag may be overtaken, never the last one).
    sent_last = Counter((tab.frame, tab.drag_x(result.sent - 1)) for tab, result in
                        zip(tabs, results, strict=True))
    assert last_poses == sent_last


def test_workers_spread_the_tabs_over_processes_behind_one_port(tmp_path: Path) -> None:
    served = Served("--sessions-dir", "recorded", "-k", "4", "--workers", "2", cwd=tmp_path)
    tabs: list[DraggingTab] = []
    try:
        tabs = [DraggingTab(served.port, frame) for frame in ("dust_1", "dust_2")]
        results = drag_together(tabs, seconds=1.5, rate=20.0, seed=2, settle=60.0)
        cpus = {pid: thread_cpus(pid) for pid in children(served.process.pid, b"serve")}
        fit_cpus = [thread_cpus(pid) for worker in cpus for pid in children(worker, b"spawn")]
    finally:
        for tab in tabs:
            tab.close()
        # Ctrl-C in a terminal: the front stops each worker, and every one exits cleanly.
        code, out, err = served.stop(signal.SIGINT, group=True)
    assert code == 0, err
    assert "Traceback" not in err, err
    assert out.count("serving on") == 1, out  # one URL: the front's
    # Each worker numbers its clients from 0: two tabs owning gizmos of client 0 are in two
    # different processes.
    assert [tab.owner for tab in tabs] == ["0", "0"]
    for result in results:
        assert result.answered == result.sent == 30
    folders = sorted((tmp_path / "recorded").iterdir())
    assert len(folders) == 2
    for folder in folders:
        lines = [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]
        assert lines[-1]["kind"] == "footer"
        assert any(line.get("name") == "move_frame" for line in lines)
    # With two CPUs or more, each worker's threads started by the server (viser's, the drawing
    # thread, the recorders') run on a CPU of its own; its fit worker may use them all.
    usable = sorted(os.sched_getaffinity(0))
    assert len(cpus) == 2
    if len(usable) >= 2:
        own = []
        for per_thread in cpus.values():  # most threads are pinned (not numpy's BLAS ones)
            (cpu, count), = Counter(c for c in per_thread if len(c) == 1).most_common(1)
            assert count > len(per_thread) // 2 and len(set(per_thread)) <= 2
            own.append(min(cpu))
        assert sorted(own) == usable[:2]
        assert fit_cpus and all(frozenset(usable) in per_thread for per_thread in fit_cpus)


def children(pid: int, marker: bytes) -> list[int]:
    """The child processes of ``pid`` whose command line holds ``marker``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            command = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if parent == pid and marker in command:
            found.append(int(stat.parent.name))
    return found


def thread_cpus(pid: int) -> list[frozenset[int]]:
    """The CPUs each thread of process ``pid`` may run on."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out.append(frozenset(os.sched_getaffinity(int(task.name))))
        except OSError:  # the thread ended meanwhile
            continue
    return out


def test_serve_refuses_a_bad_worker_count(capsys) -> None:
    assert main(["serve", "--no-record", "--workers", "0"]) == 2
    assert "--workers must be between 1 and 64" in capsys.readouterr().err
