"""``workbench serve`` as a user runs it: a real process, a real websocket client, Ctrl-C."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.server import geometry
from workbench.server.wsclient import ViserWebsocketClient


def start(*args: str, cwd: Path) -> tuple[subprocess.Popen, int]:
    process = subprocess.Popen(
        [sys.executable, "-m", "workbench", "serve", "--port", "0", *args],
        cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        match = re.search(r"serving on http://127\.0\.0\.1:(\d+)", line)
        if match:
            return process, int(match.group(1))
    process.kill()
    raise AssertionError(f"serve did not print its URL: {process.communicate()}")


def stop(process: subprocess.Popen, sig: int = signal.SIGINT) -> tuple[int, str, str]:
    process.send_signal(sig)
    try:
        out, err = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        raise
    return process.returncode, out, err


def events(tmp_path: Path) -> list[dict]:
    files = list((tmp_path / "recorded").glob("*/events.jsonl"))
    if not files:
        return []
    return [json.loads(line) for line in files[0].read_text().splitlines() if line.strip()]


def test_serve_records_and_stops_on_sigterm(tmp_path: Path) -> None:
    process, port = start("--sessions-dir", "recorded", "-k", "5", cwd=tmp_path)
    try:
        client = ViserWebsocketClient(port)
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
        code, out, err = stop(process, signal.SIGTERM)
    assert code == 0, err
    assert "shutting down" in out
    assert len(list((tmp_path / "recorded").iterdir())) == 1
    lines = events(tmp_path)
    assert lines[0]["settings"]["n_components"] == 5
    moves = [line for line in lines if line.get("name") == "move_frame"]
    assert moves and moves[-1]["args"]["x"] == pytest.approx(0.6)
    assert lines[-1]["kind"] == "footer"


def test_serve_no_record_stops_on_ctrl_c(tmp_path: Path) -> None:
    process, port = start("--no-record", cwd=tmp_path)
    try:
        client = ViserWebsocketClient(port)
        assert client.wait_for(lambda: client.frames > 0, 30)
        client.close()
    finally:
        code, out, err = stop(process, signal.SIGINT)
    assert code == 0, err
    assert "shutting down" in out
    assert not (tmp_path / "sessions").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--port", "70000"], "--port"), (["missing.npz"], "no dataset"), (["-k", "0"], "n_components")],
)
def test_serve_refuses_bad_arguments(capsys, args: list[str], message: str) -> None:
    assert main(["serve", "--no-record", *args]) == 2
    assert message in capsys.readouterr().err
