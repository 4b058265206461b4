"""Where a server's drag goes: py-spy's collapsed stacks (``py-spy record --gil -f raw``) summed
into the phases of a drag, in ms per drag.

Each sample is given to the first phase (in the order of :data:`PHASES`) one of whose patterns
names a frame of its stack, so the GMR inside the recorder's snapshot counts as GMR, not as
recording. ``--gil`` samples only the thread holding the interpreter lock: what keeps the other
tabs waiting.

Run: ``python benchmarks/profile_table.py STACKS.txt --drags N [--rate HZ]`` (``bench_tabs.py
--profile DIR --profile-format txt`` prints it for each scenario).
"""

from __future__ import annotations

import argparse
import re
from collections import Counter
from pathlib import Path

PHASES: tuple[tuple[str, str], ...] = (
    ("GMR (model.reproduce)", r"Regression\.reproduce|model/reproduction\.py"),
    ("task parameters, memory", r"task_parameters|_compute_memory|kept_frames"),
    ("LQR stiffness", r"lqr_stiffness"),
    ("rerun logging", r"LogThread\._run|RerunLogger|rerun_"),
    ("recorder: event, snapshot", r"Recorder\._on_event|SnapshotTaker"),
    ("plots", r"PlotsPanel\.draw"),
    ("flow tube", r"draw_tube|tube_vertices"),
    ("trajectory, tool, fading", r"draw_outputs|draw_tool|_draw_fading|draw_comparison|_draw_gizmos"),
    ("panels: fields, readout", r"server/panels/"),
    ("other drawing", r"ClientView\.render"),
    ("drag handling", r"_apply_drag|move_frame|_gizmo_callback|coalesce\.py"),
    ("viser event loop", r"_background_worker|asyncio/|websockets/|viser/"),
)
"""(phase, pattern) in the order samples are given to them; the rest is "other"."""


def phase_table(stacks: list[tuple[str, int]]) -> Counter:
    """Samples per phase of ``(collapsed stack, count)`` lines."""
    patterns = [(name, re.compile(pattern)) for name, pattern in PHASES]
    table: Counter = Counter()
    for stack, count in stacks:
        name = next((name for name, pattern in patterns if pattern.search(stack)), "other")
        table[name] += count
    return table


def read_stacks(path: Path) -> list[tuple[str, int]]:
    """py-spy's raw output: one ``frame;frame;... count`` line per distinct stack."""
    out = []
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if stack and count.isdigit():
            out.append((stack, int(count)))
    return out


def format_table(table: Counter, drags: float, rate: float) -> str:
    """The phases in ms per drag (``samples / rate / drags``), largest first, and their total."""
    per_drag = {name: samples / rate / max(drags, 1.0) * 1e3 for name, samples in table.items()}
    lines = [f"  {ms:6.2f} ms  {name}" for name, ms in sorted(per_drag.items(), key=lambda kv: -kv[1])]
    lines.append(f"  {sum(per_drag.values()):6.2f} ms  total (samples holding the interpreter lock)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stacks", type=Path, help="py-spy record -f raw output")
    parser.add_argument("--drags", type=float, required=True, help="drags in the recording")
    parser.add_argument("--rate", type=float, default=100.0, help="py-spy samples per second")
    args = parser.parse_args(argv)
    print(format_table(phase_table(read_stacks(args.stacks)), args.drags, args.rate))


if __name__ == "__main__":
    main()
