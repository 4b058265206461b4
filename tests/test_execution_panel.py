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


def test_the_chosen_controller_runs_and_a_push_is_recorded_and_drawn(view: ClientView) -> None:
    panel, s = view.robot, view.session
    assert panel.controller.value == "lqr" and panel.push_button.disabled
    panel.controller.value = "spring_damper"
    panel._on_run(None)
    assert s.events[-1].args["controller"] == "spring_damper" and not panel.push_button.disabled
    wait_for(lambda: panel.run.stepper.steps >= 10, "ten control steps")
    panel.push(np.array([1.0, 0.0, 0.0, 0.0]))
    wait_for(lambda: panel.run.stepper.steps >= 20, "ten more control steps")
    panel.stop()
    record = s.events[-1].args
    assert record["controller"] == "spring_damper"
    pushes = [(step, changes["push"]) for step, changes in record["schedule"] if "push" in changes]
    assert len(pushes) == 1 and pushes[0][1][0] > 0 and pushes[0][1][1:] == [0.0, 0.0, 0.0]
    assert s.last_execution.pushes == [(pytest.approx(pushes[0][0] * 0.05), tuple(pushes[0][1]))]
    wait_for(lambda: panel.push_button.disabled, "the push button to be disabled")
    view.render()
    # the spring-damper's stiffness is the same everywhere: one colour along the path
    assert np.all(panel.path.colors == panel.path.colors[0, 0])
    first = panel.path.points.copy()
    panel.controller.value = "lqr"
    panel._on_run(None)
    wait_for(lambda: panel.run.stepper.steps >= 60, "sixty control steps")
    panel.stop()
    view.wait_idle()
    view.render()
    assert s.events[-1].args["controller"] == "lqr"
    assert panel.previous_path.visible
    np.testing.assert_array_equal(panel.previous_path.points, first)
    # the LQR's stiffness varies along the movement, and so does the path's colour
    assert len(np.unique(panel.path.colors.reshape(-1, 3), axis=0)) > 3


def test_the_stiffness_plot_shows_the_robot_soften_where_a_frame_is_not_seen(view: ClientView) -> None:
    s = view.session
    data = view.plots.stiffness_plot.data
    plan = s.lqr_plan()
    n = len(plan.stiffness) - 1
    expected = np.linalg.slogdet(plan.stiffness[:n])[1] / np.log(10.0)
    t, log10_kp = np.asarray(data[0]), np.asarray(data[1])
    keep = np.ones(len(t), dtype=bool)
    middle = int(np.argmax(np.asarray(data[-1])))
    keep[middle - 1:middle + 2] = False  # the three samples inserted for the time marker
    np.testing.assert_allclose(log10_kp[keep][:n], expected, rtol=1e-12)
    s.set_observed("dust_1", False)
    view.render()
    hidden = np.asarray(view.plots.stiffness_plot.data[1])
    # softer where dust_1 mattered (its precision falls by ~4 decades there): over a decade
    softer = log10_kp - hidden
    assert softer.max() > 1.0
    assert 1.0 < t[np.argmax(softer)] < 2.5
