"""The Robot panel in-process, on a real ViserServer on loopback: Stop, a frame moved during a
run, and what the scene shows. (The full untick / tick story runs in Chromium.)"""

from __future__ import annotations

import time

import numpy as np
import pytest
import viser

from workbench.server import ClientView
from workbench.session import Session


@pytest.fixture
def view():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    client_view = ClientView(server, Session(), background=False)
    yield client_view
    client_view.close()
    server.stop()


def wait_for(predicate, what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_stop_ends_the_run_and_records_it(view: ClientView) -> None:
    panel, s = view.robot, view.session
    assert panel.stop_button.disabled and not panel.run_button.disabled
    panel._on_run(None)
    assert panel.run_button.disabled and not panel.stop_button.disabled
    wait_for(lambda: panel.run.stepper.steps >= 10, "ten control steps")
    panel.stop()
    assert not panel.running
    names = [e.name for e in s.events]
    assert names == ["start_robot", "stop_robot"]
    record = s.events[-1].args
    assert record["completed"] is False and record["steps"] >= 10
    run = s.last_execution
    assert len(run.wall_time) == record["steps"] and not run.completed
    assert view.status_message.startswith("Robot: stopped at phase")
    view.wait_idle()
    wait_for(lambda: not panel.stop_button.disabled or not panel.running, "the buttons")
    assert not panel.run_button.disabled and panel.stop_button.disabled
    view.render()
    assert panel.path.visible
    np.testing.assert_allclose(
        panel.path.points[-1, 1], view.scene.positions(run.position[-1]), atol=1e-6
    )
    assert panel.phase_plot.visible and panel.confidence_plot.visible


def test_moving_a_frame_during_the_run_changes_the_reference_from_then_on(view: ClientView) -> None:
    panel, s = view.robot, view.session
    frame = s.movable_frames[0]
    x, y, _ = s.poses[frame]
    unmoved = s.execute()
    panel._on_run(None)
    wait_for(lambda: panel.run.stepper.steps >= 20, "twenty control steps")
    s.move_frame(frame, x=x - 0.05)
    wait_for(lambda: panel.run.stepper.steps >= 40, "twenty more control steps")
    panel.stop()
    record = s.events[-1].args
    moved_at = next(step for step, changes in record["schedule"][1:] if "poses" in changes)
    assert 20 <= moved_at < 40
    reference = s.last_execution.reference
    np.testing.assert_array_equal(reference[:moved_at], unmoved.reference[:moved_at])
    assert np.abs(reference[moved_at:] - unmoved.reference[moved_at:len(reference)]).max() > 0.01


def test_a_refit_during_the_run_ends_it_unrecorded(view: ClientView) -> None:
    panel, s = view.robot, view.session
    panel._on_run(None)
    wait_for(lambda: panel.run.stepper.steps >= 5, "five control steps")
    s.refit(fusion="frames")
    wait_for(lambda: not panel.running, "the run to end")
    assert [e.name for e in s.events] == ["start_robot", "refit"]
    assert "the model changed; the run is not recorded" in view.status_message
    assert s.last_execution is None
