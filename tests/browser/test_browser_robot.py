"""Run robot in the browser: untick a dust area during the run, the robot waits for it, tick it
again, the run finishes; the run is in events.jsonl.

dust_2 is the frame unticked: with the gate at log10 precision 11.2 (the fitted model's lowest
precision is 11.9 with every frame seen, 10.97 without dust_2) the robot needs it from ~4.3 s of
phase on, which leaves the click seconds to arrive even on a slow machine."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from browser_driver import WorkbenchPage, wait_until

pytestmark = pytest.mark.browser

GATE = 11.2
RUN_TIMEOUT = 90.0  # the run takes ~15 s of wall clock plus the wait; generous on a busy machine
WAITING = re.compile(r"Robot: waiting for dust_2: log10 precision (\d+\.\d) < gate (\d+\.\d)")
_POSITION_JS = "(name) => window.__viserMutable.nodeRefFromName[name].position.toArray()"


def test_the_robot_waits_for_an_unticked_frame_and_finishes_once_it_is_seen(tab: WorkbenchPage) -> None:
    tab.set_number("Confidence", "gate below log10 precision", GATE)
    tab.wait_event("set_confidence_threshold", lambda a: a == {"log10_value": GATE})
    box = tab.checkbox("dust_2", "observed")
    tab.click("Robot", "Run robot")
    tab.wait_event("start_robot")
    clicked = time.monotonic()
    box.uncheck()  # well before the phase where dust_2 matters
    tab.wait_event("set_observed", lambda a: a == {"name": "dust_2", "flag": False})
    print(f"the click during the run reached the session after {time.monotonic() - clicked:.2f} s")

    status = wait_until(lambda: WAITING.search(tab.status()), "the waiting status", RUN_TIMEOUT)
    confidence, threshold = (float(v) for v in status.groups())
    assert confidence <= threshold  # (both rounded to 0.1)
    # while it waits the phase stays put and the broom comes to rest on the held point. The LQR
    # brakes from full speed and rings about that point for a second or two (about 1 mm, see
    # Session.execute with the same gate), so one still pair of reads can be a turning point:
    # rest means four reads 0.3 s apart that agree
    def settled():
        reads = [np.array(tab.page.evaluate(_POSITION_JS, "/tool"))]
        for _ in range(3):
            tab.page.wait_for_timeout(300)
            reads.append(np.array(tab.page.evaluate(_POSITION_JS, "/tool")))
        spread = np.ptp(np.stack(reads), axis=0).max()
        return reads[-1].tolist() if spread < 1e-5 else None

    tool = np.array(wait_until(settled, "the broom to come to rest while waiting", RUN_TIMEOUT))
    tab.page.wait_for_timeout(1000)
    assert WAITING.search(tab.status()), "the robot stopped waiting with dust_2 still unticked"
    np.testing.assert_allclose(tab.page.evaluate(_POSITION_JS, "/tool"), tool, atol=1e-4)
    phase = tab.plot("Robot: phase")
    assert phase is not None
    labels = phase["labels"]
    waiting = phase["data"][labels.index("waiting")]
    assert waiting.max() == 1.0  # the waiting interval is shaded

    box.check()
    wait_until(lambda: "Robot: completed in" in tab.status(), "the run to finish", RUN_TIMEOUT)
    stop = tab.wait_event("stop_robot")["args"]
    assert stop["completed"] is True
    names = [e["name"] for e in tab.events()]
    assert names[names.index("start_robot"):] == [
        "start_robot", "set_observed", "set_observed", "stop_robot"
    ]
    toggles = [step for step, changes in stop["schedule"] if "observed" in changes]
    assert len(toggles) == 3 and toggles[0] == 0  # the start state, the untick, the tick
    path = tab.page.evaluate(
        "(name) => Array.from(window.__viserSceneTree.getState()[name].message.props.points)",
        "/robot/path",
    )
    assert len(path) == 6 * (stop["steps"] - 1)  # one segment per control step, drawn
