"""A recording process killed with SIGKILL mid-session: events.jsonl stays parseable up to its last
complete line, the session is listed as incomplete and replay rebuilds a full .rrd."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from workbench import cli, recording
from workbench.io import save_dataset
from workbench.tasks.dust import generate_dataset

RECORDING_LOOP = """
import sys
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
"""


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """Folder of a session whose recording process was SIGKILLed after >= 40 events."""
    root = tmp_path_factory.mktemp("kill")
    dataset = save_dataset(root / "dust.npz", generate_dataset(6, seed=5))
    sessions_dir = root / "sessions"
    proc = subprocess.Popen(
        [sys.executable, "-c", RECORDING_LOOP, str(dataset), str(sessions_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        folder = Path(proc.stdout.readline().strip())
        assert folder.name, proc.stderr.read()
        deadline = time.monotonic() + 60
        while _lines(folder / "events.jsonl") < 41:
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the recording process wrote too few events"
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    return folder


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
    try:
        reader = RrdReader(killed / "session.rrd")
        found = reader.stream(store=reader.recordings()[0]).to_chunks()
    except RuntimeError as error:
        assert "exceeds file size" in str(error)  # a torn last message, nothing else
        return
    assert "/world/demos" in {c.entity_path for c in found}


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
