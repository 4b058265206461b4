"""benchmarks/profile_table.py: py-spy stacks summed into a drag's phases (counted by hand)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _module():
    spec = importlib.util.spec_from_file_location("profile_table", BENCHMARKS / "profile_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RUN = "Thread.run (threading.py:982)"
RECORDER = "Recorder._on_event (workbench/recording/recorder.py:170)"
STACKS = "\n".join([
    f"{RUN};{RECORDER};SnapshotTaker.take (workbench/recording/snapshot.py:81);"
    "Regression.reproduce (workbench/model/regression.py:108) 30",
    f"{RUN};{RECORDER};EventLog.write (workbench/recording/events.py:124) 10",
    f"{RUN};ClientView.render (workbench/server/view.py:469);"
    "PlotsPanel.draw (workbench/server/panels/plots.py:126) 20",
    "WebsockServer._background_worker (viser/infra/_infra.py:881);EpollSelector.select (selectors.py:468) 15",
    f"{RUN};something.else (x.py:1) 5",
    "not a stack line",
])


def test_each_sample_goes_to_its_first_phase_in_order(tmp_path):
    """The GMR inside the recorder's snapshot counts as GMR; the plots are plots although a
    panel; 80 samples at 100 Hz over 10 drags are 80 ms per drag in all."""
    table = _module()
    path = tmp_path / "stacks.txt"
    path.write_text(STACKS)
    stacks = table.read_stacks(path)
    assert len(stacks) == 5  # the malformed line is skipped
    phases = table.phase_table(stacks)
    assert phases == {"GMR (model.reproduce)": 30, "recorder: event, snapshot": 10, "plots": 20,
                      "viser event loop": 15, "other": 5}
    text = table.format_table(phases, drags=10, rate=100.0)
    lines = text.splitlines()
    assert lines[0].split() == ["30.00", "ms", "GMR", "(model.reproduce)"]  # 30 / 100 / 10 s
    assert lines[-1].split()[0] == "80.00"
