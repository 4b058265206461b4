"""A rerun file that cannot be closed (its writer stopped) fails the close within a bound."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import rerun as rr

from workbench.recording import rerun_log
from workbench.recording.rerun_log import RerunLogger


def test_a_close_that_never_returns_fails_within_the_flush_timeout(tmp_path: Path, monkeypatch) -> None:
    logger = RerunLogger(tmp_path / "session.rrd", "close-bound")
    release = threading.Event()
    real_disconnect = logger.rec.disconnect
    monkeypatch.setattr(logger.rec, "disconnect", lambda: release.wait())  # rerun's hang
    monkeypatch.setattr(rerun_log, "FLUSH_TIMEOUT", 0.5)
    unregistered = []
    monkeypatch.setattr(rr, "unregister_shutdown", lambda: unregistered.append(True))
    start = time.monotonic()
    with pytest.raises(RuntimeError, match="session.rrd did not close within 0.5 s"):
        logger.close()
    assert time.monotonic() - start < 5.0 and unregistered == [True]
    release.set()
    real_disconnect()


def test_an_error_of_the_close_reaches_the_caller(tmp_path: Path, monkeypatch) -> None:
    logger = RerunLogger(tmp_path / "session.rrd", "close-error")
    real_disconnect = logger.rec.disconnect

    def broken() -> None:
        raise OSError("No space left on device")

    monkeypatch.setattr(logger.rec, "disconnect", broken)
    with pytest.raises(OSError, match="No space left"):
        logger.close()
    real_disconnect()
