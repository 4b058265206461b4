"""A recording process killed with SIGKILL mid-session: events.jsonl stays parseable up to its last
complete line, the session is listed as incomplete and replay rebuilds a full .rrd."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from workbench import cli, recording
from workbench.io import save_dataset
from workbench.tasks.dust import generate_dataset

RECORDING_LOOP = """
import sys, time
from workbench.recording import record
from workbench.session import Session

session = Session(dataset=sys.argv[1])
folder = record(session, sys.argv[2])
print(folder, flush=True)
i = 0
while True:  # a user dragging a frame and scrubbing time until the server is killed
    session.move_frame("dust_1", x=0.40 + 0.002 * (i % 100), y=-0.05)
    session.set_time(0.05 * (i % 200))
    i += 1
    time.sleep(0.02)  # about 25 drags a second, as a mouse sends them
"""


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _readline(stream, deadline: float = 120.0) -> str:
    """One line of a child's stdout, read on a thread: a child that never prints fails the test
    after ``deadline`` seconds instead of blocking it forever."""
    box: list[str] = []
    reader = threading.Thread(target=lambda: box.append(stream.readline()), daemon=True)
    reader.start()
    reader.join(deadline)
    assert box, f"the recording process printed no line within {deadline} s"
    return box[0]


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """Folder of a session whose recording process was SIGKILLed after >= 40 events and a few
    batches of its rrd."""
    root = tmp_path_factory.mktemp("kill")
    dataset = save_dataset(root / "dust.npz", generate_dataset(6, seed=5))
    sessions_dir = root / "sessions"
    stderr_path = root / "stderr.txt"
    with open(stderr_path, "w") as stderr:  # a file, not a pipe: the child never blocks on it
        proc = subprocess.Popen(
            [sys.executable, "-c", RECORDING_LOOP, str(dataset), str(sessions_dir)],
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
        )
    try:
        folder = Path(_readline(proc.stdout).strip())
        assert folder.name, stderr_path.read_text()
        deadline = time.monotonic() + 60
        # rerun's batcher writes the rrd every BATCH_TICK s: let it write a few times
        settled = time.monotonic() + 3 * recording.BATCH_TICK
        while _lines(folder / "events.jsonl") < 41 or time.monotonic() < settled:
            assert proc.poll() is None, stderr_path.read_text()
            assert time.monotonic() < deadline, "the recording process wrote too few events"
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    return folder


def _entities(path: Path) -> tuple[set[str], str | None]:
    """Entity paths of the chunks readable from an rrd without footer, and the error that kept
    rerun's Python reader from reading the file (a torn last message), or None.

    For a file without footer, rerun's ``RrdReader`` scans the whole file for its stores before it
    yields a single chunk, so a torn last message makes it yield nothing. Then the file is read
    chunk by chunk with rerun's own streaming reader, ``rerun rrd print``, which stops at the torn
    message: what it lists is what was flushed before the kill.
    """
    try:
        reader = RrdReader(path)
        return {c.entity_path for c in reader.stream(store=reader.recordings()[0])}, None
    except RuntimeError as error:
        torn = str(error)
    printed = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "print", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert printed.returncode == 0, printed.stderr[-2000:]
    found = set(re.findall(r"^Chunk\(\S+\) with .* - (/\S*) - ", printed.stdout, re.MULTILINE))
    return found, torn


def test_events_parse_up_to_the_last_complete_line(killed):
    log = recording.read_events(killed)
    assert not log.complete
    raw = (killed / "events.jsonl").read_bytes()
    complete_lines = raw.count(b"\n")
    assert len(log.events) == complete_lines - 1  # all but the header
    assert log.torn_line in (None, complete_lines + 1)
    assert [e["seq"] for _, e in log.events] == list(range(len(log.events)))


def test_sessions_lists_it_as_incomplete(killed, capsys):
    (info,) = recording.list_sessions(killed.parent)
    assert not info.complete and info.n_events >= 40
    assert cli.main(["sessions", "--sessions-dir", str(killed.parent)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if killed.name in line)
    assert row.rstrip().endswith("no") or "torn line" in row


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_the_live_rrd_is_readable_without_its_footer(killed):
    """Flushed data survives the kill. The kill may land while rerun's writer thread is in the
    middle of a message; then only that torn tail is unreadable (replay rebuilds the file)."""
    found, error = _entities(killed / "session.rrd")
    assert error is None or "exceeds file size" in error  # a torn last message, nothing else
    assert "/world/demos" in found and "/events" in found


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_torn_rrd_tail_still_yields_the_flushed_chunks(killed, tmp_path):
    """The torn-tail case made certain: the killed file cut in the middle of its last message."""
    data = (killed / "session.rrd").read_bytes()
    torn = tmp_path / "torn.rrd"
    torn.write_bytes(data[: len(data) - 7])
    found, error = _entities(torn)
    assert error is not None and "exceeds file size" in error
    assert "/world/demos" in found and "/events" in found


def test_replay_rebuilds_a_full_rrd(killed, tmp_path):
    log = recording.read_events(killed)
    out = tmp_path / "rebuilt.rrd"
    session = recording.replay(killed, rrd=out)
    assert len(session.events) == len(log.events)
    reader = RrdReader(out)
    reader.store()  # closed cleanly: has its footer
    seqs = []
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        if chunk.entity_path == "/events":
            seqs.extend(chunk.to_record_batch().column("event").to_pylist())
    assert sorted(seqs) == [-1] + [e["seq"] for _, e in log.events]
    last_time = next(e for _, e in reversed(log.events) if e["name"] == "set_time")
    assert session.time == last_time["args"]["t"]
    move = next(e for _, e in reversed(log.events) if e["name"] == "move_frame")
    assert session.poses["dust_1"][0] == move["args"]["x"]
    assert np.isfinite(session.reproduction.mean).all()
