"""CONTRIBUTING's limits hold: no function over 60 lines, no module over 500 (checked by
``scripts/check_limits.py`` with ``ast``). The checker itself is checked on a file written here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHECKER = ROOT / "scripts" / "check_limits.py"


def _run(*paths: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CHECKER), *map(str, paths)], capture_output=True,
                          text=True, timeout=60)


def test_the_checker_finds_a_long_function_and_a_long_module(tmp_path: Path) -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(60))  # def line + 60 = 61 lines
    (tmp_path / "long.py").write_text(f"def long():\n{body}\n\n\ndef short():\n    return 1\n")
    (tmp_path / "big.py").write_text("\n".join(f"X{i} = {i}" for i in range(501)) + "\n")
    fine = "\n".join(f"    y{i} = {i}" for i in range(59))  # 60 lines: at the limit, fine
    (tmp_path / "fine.py").write_text(f"def fine():\n{fine}\n")
    done = _run(tmp_path)
    assert done.returncode == 1
    lines = done.stdout.splitlines()
    assert lines == [f"{tmp_path / 'big.py'}: module, 501 lines (limit 500)",
                     f"{tmp_path / 'long.py'}:1 long, 61 lines (limit 60)"]


def test_the_workbench_holds_the_limits() -> None:
    done = _run(*(ROOT / part for part in ("workbench", "benchmarks", "scripts", "examples")))
    assert done.returncode == 0 and done.stdout == "", done.stdout
