"""``serve`` ends in one line when it cannot listen where asked, and its child processes end with
it even when it is killed with SIGKILL (no clean-up of its own runs then)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import pytest

from workbench.server.binding import check_bindable

LIFETIME = 30.0
"""Seconds a child is given to notice its parent died (it looks twice a second)."""


def _serve(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", "serve", "--no-record", *args],
                          capture_output=True, text=True, timeout=60)


def test_a_busy_port_says_so_instead_of_moving_on():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = _serve("--port", str(port))
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert f"port {port} on 127.0.0.1 is in use" in done.stderr and "--port 0" in done.stderr
    assert "serving on" not in done.stdout


def test_an_address_of_another_machine_exits_at_once():
    # 192.0.2.1 is TEST-NET-1 (RFC 5737): never an address of this machine; binding it sends nothing.
    done = _serve("--host", "192.0.2.1", "--port", "0")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "cannot listen on 192.0.2.1: it is not an address of this machine" in done.stderr


def test_a_free_port_and_any_port_pass_the_check():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    check_bindable("127.0.0.1", port)
    check_bindable("127.0.0.1", 0)
    with pytest.raises(ValueError, match="not a known host name"):
        check_bindable("no-such-host.invalid", 0)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for a reaper has ended)."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _wait_gone(pids: list[int]) -> list[int]:
    deadline = time.monotonic() + LIFETIME
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


POOL_OWNER = textwrap.dedent("""
    import os, sys, time
    from workbench.session.progress import ProgressProcessPool
    pool = ProgressProcessPool(max_workers=1)
    print(pool.submit(os.getpid).result(), flush=True)
    time.sleep(600)
""")


def _child_of_killed_owner(command: list[str]) -> int:
    """Start ``command`` (it prints the pid of a child process it started), check the child is
    alive, kill the owner with SIGKILL; returns the child's pid."""
    owner = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        child = int(owner.stdout.readline())
        assert _alive(child)
    finally:
        owner.kill()
        owner.wait()
    return child


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_fit_worker_ends_when_its_server_is_killed():
    worker = _child_of_killed_owner([sys.executable, "-c", POOL_OWNER])
    assert _wait_gone([worker]) == []


LATE_WATCHER = textwrap.dedent("""
    import multiprocessing, os, sys, time

    def child(started):
        parent = multiprocessing.parent_process().pid
        started.set()
        while os.getppid() == parent:  # the parent dies before the watch starts
            time.sleep(0.02)
        from workbench.lifeline import exit_with_parent
        exit_with_parent(interval=0.1)
        time.sleep(600)

    if __name__ == "__main__":
        context = multiprocessing.get_context("spawn")
        started = context.Event()
        process = context.Process(target=child, args=(started,))
        process.start()
        started.wait(60)
        print(process.pid, flush=True)
        time.sleep(600)
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_child_whose_parent_died_before_it_started_watching_ends_too(tmp_path):
    """The watch knows the parent from multiprocessing, not from getppid() when it starts: a fit
    worker whose server was killed while it started up used to watch init for ever."""
    script = tmp_path / "late_watcher.py"
    script.write_text(LATE_WATCHER)
    child = _child_of_killed_owner([sys.executable, str(script)])
    assert _wait_gone([child]) == []


def _children(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    if int(handle.read().rsplit(")", 1)[1].split()[1]) == pid:
                        found.append(int(entry))
            except (FileNotFoundError, ProcessLookupError):
                continue
    return found


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_workers_end_when_the_front_is_killed():
    front = subprocess.Popen(
        [sys.executable, "-m", "workbench", "serve", "--no-record", "--port", "0", "--workers", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        for line in front.stdout:
            if "serving on" in line:
                break
        workers = _children(front.pid)
        assert len(workers) == 2
    finally:
        front.send_signal(signal.SIGKILL)
        front.wait()
    assert _wait_gone(workers) == []


def test_a_public_host_bounds_the_sessions_folder_unless_told_otherwise(capsys):
    from workbench.cli import build_parser
    from workbench.commands.serve import _max_sessions_size
    from workbench.recording.retention import parse_size

    def size(*argv: str) -> int | None:
        return _max_sessions_size(build_parser().parse_args(["serve", *argv]))

    assert size() is None and size("--host", "127.0.0.1") is None
    assert size("--host", "0.0.0.0") == parse_size("2GB") == 2 * 10**9
    assert "keeping at most 2GB of sessions" in capsys.readouterr().err
    assert size("--host", "0.0.0.0", "--max-sessions-size", "5GB") == 5 * 10**9
    assert size("--host", "0.0.0.0", "--no-record") is None


def test_a_sessions_folder_that_cannot_be_written_is_refused_at_start_up(tmp_path):
    taken = tmp_path / "a-file"
    taken.write_text("not a folder")
    for sessions_dir in (taken, taken / "sessions"):
        done = _serve_recorded("--sessions-dir", str(sessions_dir), "--port", "0")
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        (line,) = done.stderr.strip().splitlines()
        assert f"cannot record sessions under {sessions_dir}" in line
        assert "--sessions-dir DIR, or --no-record" in line


def _serve_recorded(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", "serve", *args],
                          capture_output=True, text=True, timeout=60)


def test_a_tab_whose_recording_cannot_start_works_unrecorded_and_says_so(tmp_path):
    import viser

    from workbench.commands.serve import recording_hook
    from workbench.server import WorkbenchApp
    from workbench.server.wsclient import ViserWebsocketClient
    from workbench.session import Session

    broken = tmp_path / "gone"
    broken.write_text("the folder became a file after start-up")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = WorkbenchApp(server, Session, on_session=recording_hook(str(broken)))
    try:
        client = ViserWebsocketClient(server.get_port())
        (view,) = app.wait_for_views(1)
        assert view.status_message.startswith(f"recording off: cannot write {broken}")
        view.session.move_frame("dust_1", x=0.5, y=0.1, yaw=0.0)  # the session works on
        assert view.wait_idle() and view.session.poses["dust_1"] == pytest.approx((0.5, 0.1, 0.0))
        client.close()
    finally:
        app.close()
        server.stop()
