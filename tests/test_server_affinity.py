"""``workbench serve --cpu K`` and the CPUs ``--workers N`` gives its workers
(:mod:`workbench.server.affinity`). Pinning runs in child processes: the test process keeps
its CPUs."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from workbench.cli import main
from workbench.server import affinity

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux only")


def run_child(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_workers_get_the_usable_cpus_in_order_or_none_when_there_are_too_few(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {5, 1, 3})
    assert affinity.worker_cpus(2) == [1, 3]
    assert affinity.worker_cpus(3) == [1, 3, 5]
    assert affinity.worker_cpus(4) == [None] * 4  # more workers than CPUs: the kernel places them


def test_pin_moves_the_thread_and_the_threads_it_starts_and_restore_gives_all_back():
    usable = sorted(os.sched_getaffinity(0))
    cpu = usable[-1]
    out = run_child(
        "import os, threading\n"
        "from workbench.server import affinity\n"
        f"affinity.pin({cpu})\n"
        "seen = []\n"
        "t = threading.Thread(target=lambda: seen.append(sorted(os.sched_getaffinity(0))))\n"
        "t.start(); t.join()\n"
        "print(sorted(os.sched_getaffinity(0)), seen[0], sorted(affinity.unpinned()))\n"
        "affinity.restore(affinity.unpinned())\n"
        "print(sorted(os.sched_getaffinity(0)))\n"
    )
    assert out.splitlines() == [f"[{cpu}] [{cpu}] {usable}", f"{usable}"]


def test_pin_refuses_a_cpu_the_process_may_not_use():
    usable = sorted(os.sched_getaffinity(0))
    with pytest.raises(ValueError, match=rf"--cpu 9999: this process may use CPUs \[{usable[0]}"):
        affinity.pin(9999)
    assert sorted(os.sched_getaffinity(0)) == usable and affinity.unpinned() is None


def test_the_fit_worker_of_a_pinned_server_may_use_every_cpu_again():
    usable = sorted(os.sched_getaffinity(0))
    out = run_child(
        "import os\n"
        "from workbench.server import affinity\n"
        "from workbench.server.app import _ignore_sigint\n"
        f"affinity.pin({usable[0]})\n"
        "_ignore_sigint(affinity.unpinned())  # what the fit worker runs first\n"
        "print(sorted(os.sched_getaffinity(0)))\n"
    )
    assert out == str(usable)


def test_serve_refuses_cpu_with_workers_and_a_cpu_it_may_not_use(capsys):
    assert main(["serve", "--no-record", "--workers", "2", "--cpu", "0"]) == 2
    assert "--workers N puts each worker on its own CPU already" in capsys.readouterr().err
    assert main(["serve", "--no-record", "--port", "0", "--cpu", "9999"]) == 2
    assert "--cpu 9999: this process may use CPUs" in capsys.readouterr().err
