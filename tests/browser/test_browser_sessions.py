"""Two browsers at once: independent sessions, each recorded in its own session folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from browser_driver import RESUME_GRACE, WorkbenchPage, read_events, wait_until

pytestmark = pytest.mark.browser


def test_two_browser_contexts_have_independent_recorded_sessions(open_tab) -> None:
    a: WorkbenchPage = open_tab()
    b: WorkbenchPage = open_tab()
    assert a.session_folder != b.session_folder
    importance_b = b.importance()
    trajectory_b = b.trajectory()
    pose_a = a.frame_pose("dust_1")

    # A hides dust 2; B moves dust 1 -- at the same time.
    a.checkbox("dust_2", "observed").uncheck()
    b.set_number("dust_1", "x [m]", 0.4)
    wait_until(lambda: a.importance()["dust_2"].max() == 0.0, "dust_2 unobserved in tab A")
    wait_until(lambda: b.frame_pose("dust_1")[0] == pytest.approx(0.4, abs=1e-6),
               "dust_1 moved in tab B")
    a.wait_event("set_observed", lambda args: args == {"name": "dust_2", "flag": False})
    b.wait_event("move_frame", lambda args: args["name"] == "dust_1" and args["x"] == 0.4)

    # Neither sees the other's change.
    assert b.checkbox("dust_2", "observed").is_checked()
    assert b.importance()["dust_2"].max() == pytest.approx(importance_b["dust_2"].max())
    assert np.abs(b.trajectory() - trajectory_b).max() > 1e-3  # B's own move
    assert a.frame_pose("dust_1") == pytest.approx(pose_a)
    assert float(a.number("dust_1", "x [m]")) == pytest.approx(pose_a[0])
    names_a = [e["name"] for e in a.events()]
    names_b = [e["name"] for e in b.events()]
    assert "set_observed" in names_a and "move_frame" not in names_a, names_a
    assert "move_frame" in names_b and "set_observed" not in names_b, names_b

    # Closing the tabs closes their sessions once they have waited for the tabs to come back
    # (the server's resume grace): each folder's log ends with its own events.
    for tab in (a, b):
        tab.page.context.close()
    for tab, name in ((a, "set_observed"), (b, "move_frame")):
        path = tab.session_folder / "events.jsonl"
        last = wait_until(
            lambda p=path: (lines := p.read_text().splitlines()) and '"footer"' in lines[-1]
            and json.loads(lines[-1]),
            f"the footer of {path}", timeout=RESUME_GRACE + 30,
        )
        events = read_events(tab.session_folder)
        assert [e["seq"] for e in events] == list(range(len(events)))
        assert last["n_events"] == len(events) and events[-1]["name"] == name
