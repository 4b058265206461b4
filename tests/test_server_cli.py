"""``workbench serve`` as a user runs it: a real process, a real websocket client, Ctrl-C."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.server import geometry
from workbench.server.wsclient import ViserWebsocketClient


class Served:
    """A running ``workbench serve`` in its own process group (as a terminal runs it), its
    stdout and stderr read by threads so that no read can block past a deadline."""

    def __init__(self, *args: str, cwd: Path, timeout: float = 60.0) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "workbench", "serve", "--port", "0", *args],
            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
        )
        self.out: list[str] = []
        self.err: list[str] = []
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._readers = [
            threading.Thread(target=self._read, args=(self.process.stdout, self.out, self._lines),
                             daemon=True),
            threading.Thread(target=self._read, args=(self.process.stderr, self.err, None),
                             daemon=True),
        ]
        for reader in self._readers:
            reader.start()
        self.port = self._wait_for_url(timeout)

    @staticmethod
    def _read(stream, into: list[str], lines: queue.Queue | None) -> None:
        for line in stream:
            into.append(line)
            if lines is not None:
                lines.put(line)
        if lines is not None:
            lines.put(None)  # end of output

    def _wait_for_url(self, timeout: float) -> int:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._lines.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                break
            match = re.search(r"serving on http://127\.0\.0\.1:(\d+)", line)
            if match:
                return int(match.group(1))
        self.process.kill()
        code, out, err = self._finish()
        raise AssertionError(f"serve did not print its URL (exit {code}): {out!r} {err!r}")

    def _finish(self, timeout: float = 20.0) -> tuple[int, str, str]:
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
            raise
        finally:
            for reader in self._readers:
                reader.join(5)
        return self.process.returncode, "".join(self.out), "".join(self.err)

    def stop(self, sig: int = signal.SIGINT, group: bool = False) -> tuple[int, str, str]:
        """Send ``sig`` to the server (``group``: to its whole process group, like Ctrl-C in a
        terminal) and wait; returns (exit code, stdout, stderr)."""
        if group:
            os.killpg(self.process.pid, sig)
        else:
            self.process.send_signal(sig)
        return self._finish()


def events(tmp_path: Path) -> list[dict]:
    files = list((tmp_path / "recorded").glob("*/events.jsonl"))
    if not files:
        return []
    return [json.loads(line) for line in files[0].read_text().splitlines() if line.strip()]


def test_serve_records_and_stops_on_sigterm(tmp_path: Path) -> None:
    served = Served("--sessions-dir", "recorded", "-k", "5", cwd=tmp_path)
    try:
        client = ViserWebsocketClient(served.port)
        assert client.wait_for(lambda: len(client.messages("TransformControlsMessage")) == 3, 30)
        client.send_transform_update(
            "/frames/dust_1", (0.6, 0.1, 0.0), geometry.yaw_to_wxyz(0.5), owner="0", phase="start"
        )
        client.send_transform_update(
            "/frames/dust_1", (0.6, 0.1, 0.0), geometry.yaw_to_wxyz(0.5), owner="0", phase="end"
        )
        deadline = time.monotonic() + 20
        while not any(e.get("name") == "move_frame" for e in events(tmp_path)):
            assert time.monotonic() < deadline, "the drag was not recorded"
            time.sleep(0.05)
        client.close()
    finally:
        code, out, err = served.stop(signal.SIGTERM)
    assert code == 0, err
    assert "shutting down" in out
    assert len(list((tmp_path / "recorded").iterdir())) == 1
    lines = events(tmp_path)
    assert lines[0]["settings"]["n_components"] == 5
    moves = [line for line in lines if line.get("name") == "move_frame"]
    assert moves and moves[-1]["args"]["x"] == pytest.approx(0.6)
    assert lines[-1]["kind"] == "footer"


def test_serve_no_record_stops_on_ctrl_c(tmp_path: Path) -> None:
    served = Served("--no-record", cwd=tmp_path)
    try:
        client = ViserWebsocketClient(served.port)
        assert client.wait_for(lambda: client.frames > 0, 30)
        client.close()
    finally:
        # Ctrl-C in a terminal: SIGINT to the whole process group, the fit worker included.
        code, out, err = served.stop(signal.SIGINT, group=True)
    assert code == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "shutting down" in out
    assert not (tmp_path / "sessions").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--port", "70000"], "--port"), (["missing.npz"], "no dataset"), (["-k", "0"], "n_components")],
)
def test_serve_refuses_bad_arguments(capsys, args: list[str], message: str) -> None:
    assert main(["serve", "--no-record", *args]) == 2
    assert message in capsys.readouterr().err


def test_serve_a_pbdlib_file_with_a_time_scale(tmp_path: Path) -> None:
    from _pbdlib import pbdlib_file

    path = pbdlib_file("Data02.mat")
    served = Served(str(path), "--time-scale", "0.1", "--sessions-dir", "recorded", cwd=tmp_path)
    try:
        client = ViserWebsocketClient(served.port)
        assert client.wait_for(lambda: len(client.messages("TransformControlsMessage")) == 2, 30)
        names = {m["name"] for m in client.messages("TransformControlsMessage")}
        assert names == {"/frames/frame_1", "/frames/frame_2"}
        deadline = time.monotonic() + 20
        while not events(tmp_path):
            assert time.monotonic() < deadline, "no session header"
            time.sleep(0.05)
        client.close()
    finally:
        code, out, err = served.stop(signal.SIGINT)
    assert code == 0, err
    header = events(tmp_path)[0]
    assert header["settings"]["n_components"] == 3  # the inferred task's default K
    assert header["dataset"]["time_scale"] == pytest.approx(0.1)
