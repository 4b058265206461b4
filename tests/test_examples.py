"""Every script in ``examples/`` runs headless (``WORKBENCH_EXAMPLE_HEADLESS=1``), exits 0 and says
what it did; none leaves a server running (the process ends)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
EXPECTED = {
    "01_fit_and_reproduce.py": ("fitted K = ", "seen robot, dust_pan, dust_1, dust_2:",
                                "seen robot, dust_pan, dust_1:"),
    "02_teach_a_demonstration.py": (" demonstrations, K = ", "saved the set as taught.npz"),
    "03_run_the_robot.py": ("completed in", "waited for dust_1"),
    "04_import_bags_and_serve.py": ("imported 3 bags: 3 demonstrations", "serving on http://127.0.0.1:"),
}


def test_every_example_is_checked():
    assert sorted(p.name for p in EXAMPLES) == sorted(EXPECTED)


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_an_example_runs_headless(path: Path, tmp_path: Path) -> None:
    env = dict(os.environ, WORKBENCH_EXAMPLE_HEADLESS="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run([sys.executable, str(path)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for text in EXPECTED[path.name]:
        assert text in done.stdout, (text, done.stdout)
    taught = re.search(r"(\d+) -> (\d+) demonstrations", done.stdout)
    if taught:  # one more demonstration than before
        assert int(taught.group(2)) == int(taught.group(1)) + 1
