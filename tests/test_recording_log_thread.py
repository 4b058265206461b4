"""The live recordings of a process share one logging thread: every event of every session reaches
its own session.rrd, the logging happens on that one thread, and a recorder whose logging raises
never stops the others'."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from test_recording import rows

from workbench import recording
from workbench.io import save_dataset
from workbench.recording.log_thread import LogThread
from workbench.session import Session
from workbench.tasks.dust import generate_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return save_dataset(tmp_path_factory.mktemp("data") / "dust.npz", generate_dataset(6, seed=3))


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_three_sessions_are_logged_on_one_shared_thread(dataset, tmp_path) -> None:
    loggers: list[tuple[str, int]] = []

    def wait_turn() -> None:
        current = threading.current_thread()
        loggers.append((current.name, current.ident))

    sessions = [Session(dataset=dataset) for _ in range(3)]
    folders = [recording.record(s, tmp_path / "sessions", wait_turn=wait_turn) for s in sessions]
    for i in range(12):  # interleaved, as tabs dragging at once
        for k, session in enumerate(sessions):
            session.move_frame("dust_1", x=0.45 + 0.004 * i + 0.01 * k, y=0.2)
    for folder in folders:
        recording.stop_recording(folder)
    assert len(set(loggers)) == 1 and loggers[0][0] == "rerun-log"
    for session, folder in zip(sessions, folders, strict=True):
        assert recording.read_events(folder).footer["n_events"] == 12
        seq, _, _ = rows(folder / "session.rrd", "/events", "TextLog:text")
        assert list(seq) == [-1, *(e.seq for e in session.events)]


class Fake:
    """A recorder for the thread: ``items`` to log one at a time, ``broken`` raises."""

    def __init__(self, items: int, broken: bool = False) -> None:
        self.left, self.broken, self.logged = items, broken, 0
        self.done = threading.Event()

    def due(self, now: float) -> float | None:
        return 0.0 if self.left else None

    def serve(self) -> bool:
        self.left -= 1
        if self.broken:
            raise RuntimeError("a broken logger")
        self.logged += 1
        if not self.left:
            self.done.set()
        return not self.left


def test_a_recorder_that_raises_does_not_stop_the_others(caplog) -> None:
    thread = LogThread("test-log")
    broken, good = Fake(3, broken=True), Fake(5)
    thread.add(broken)
    thread.add(good)
    assert good.done.wait(10.0)
    assert good.logged == 5 and broken.left == 0  # served in turn, each error logged
    assert caplog.text.count("logging a batch failed") == 3 and thread.alive
    late = Fake(2)  # a recorder that comes later is served by the same thread
    thread.add(late)
    thread.wake()
    assert late.done.wait(10.0)
