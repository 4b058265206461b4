"""The recording's log view words every event a Session emits (#29: add_demonstration was logged
as a raw dict); each line against the event's own arguments."""

from __future__ import annotations

import numpy as np

from workbench.recording.event_text import describe
from workbench.session import Session


def test_every_event_of_a_session_is_worded_not_dumped():
    s = Session()
    t = np.linspace(0.0, 10.0, 30)
    samples = np.column_stack([t, np.tile(s.reproduction.mean[0], (30, 1))])
    s.add_demonstration(samples)
    s.play()
    s.pause()
    s.set_novelty_gate(True)
    s.remove_demonstration(len(s.demonstrations) - 1)
    s.execute(max_duration=0.5)  # pure: no event
    lines = {e.name: describe(e.seq, e.name, e.args) for e in s.events}
    assert lines["add_demonstration"].endswith(
        "a demonstration taught (30 steps, 10.00 s); the model refitted")
    assert lines["remove_demonstration"].endswith(f"demonstration {len(s.demonstrations) + 1} removed; "
                                                  "the model refitted")
    assert lines["set_novelty_gate"].endswith("novel placement closes the gate")
    assert lines["pause"].endswith(f"playback paused at {s.time:.2f} s")
    assert all("{" not in line for line in lines.values()), lines


def test_robot_runs_are_worded():
    assert describe(3, "start_robot", {"controller": "lqr"}) == "#3 start_robot: robot run started (lqr)"
    assert describe(4, "stop_robot", {"completed": True, "steps": 210}) == (
        "#4 stop_robot: robot run completed after 210 control steps")
