"""A robot run over the Session: the status lines, the state it reads while it runs (threshold,
windows, poses), the stop_robot record it is checked against, and execute's own arguments.

Expected values: status lines written out by hand from the run's own samples, waits placed from
the model's full ``reproduce`` (dust_1 alone closes the gate from phase 1.65 s to 4.1 s), the
demonstrations (settling tolerance), the arguments given, or a fresh Session.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.session import Session
from workbench.session.robot import LiveRun, waiting_status

DT = 0.05


MEASURED_K = 6


@pytest.fixture
def session() -> Session:
    # The waits and times below were measured on the bundled set with K = 6: pinned, so that
    # they do not depend on the task's default K.
    return Session(n_components=MEASURED_K)


def hidden_mask(session: Session, *hidden: str) -> np.ndarray:
    return np.array([name not in hidden for name in session.frame_names])


def run_to_the_end(run: LiveRun, steps: int | None = None) -> LiveRun:
    k = 0
    while run.step(end=steps is not None and k == steps - 1):
        k += 1
    return run


# -- status lines -------------------------------------------------------------------------------


def test_the_status_line_of_a_run_starting_running_and_stopped(session: Session) -> None:
    run = LiveRun(session, DT)
    assert run.status() == "Robot: starting."
    run.step()
    assert run.status() == "Robot: running, phase 0.00 s at 0.05 s."
    run.step()
    run.step()
    assert run.status() == "Robot: running, phase 0.10 s at 0.15 s."
    assert not run.step(end=True) and run.finished
    assert run.status() == "Robot: stopped at phase 0.15 s."


def test_a_run_stopped_while_waiting_says_what_it_waited_for(session: Session) -> None:
    session.set_observed("dust_1", False)
    run = run_to_the_end(LiveRun(session, DT), steps=60)
    result = run.result()
    assert result.waiting[-1] and result.phase[-1] == pytest.approx(1.6)
    shown = f"{result.confidence[-1]:.1f}"
    assert run.status() == (
        f"Robot: stopped at phase 1.60 s (waiting for dust_1: log10 precision {shown} < gate 10.9)."
    )


def test_the_waiting_status_names_the_frames_of_the_last_sample(session: Session) -> None:
    run = LiveRun(session, DT)
    for _ in range(3):
        run.step()
    stepper = run.stepper
    stepper.threshold = 14.5  # above what any frame brings: every missing frame is awaited
    stepper.step(lambda phase: hidden_mask(session, "dust_pan", "dust_2"))
    c = stepper.last_confidence
    assert waiting_status(stepper) == f"waiting for dust_pan and dust_2: log10 precision {c:.1f} < gate 14.5"
    stepper.step(lambda phase: hidden_mask(session))  # nothing missing, the gate still closed
    c = stepper.last_confidence
    assert waiting_status(stepper) == f"waiting for a frame: log10 precision {c:.1f} < gate 14.5"
    stepper.step(lambda phase: np.zeros(4, dtype=bool))  # not even the robot's frame
    assert stepper.last_confidence == -math.inf
    assert waiting_status(stepper) == "waiting for dust_pan and dust_1 and dust_2: no frame seen (gate 14.5)"


# -- the state a live run reads -----------------------------------------------------------------


def test_raising_the_threshold_during_a_run_holds_the_robot_from_that_step(session: Session) -> None:
    run = LiveRun(session, DT)
    for _ in range(10):
        run.step()
    session.set_confidence_threshold(20.0)  # above the confidence anywhere
    for _ in range(5):
        run.step()
    result = run.result()
    assert not result.waiting[:10].any() and result.waiting[10:].all()
    assert result.threshold == 20.0 and run.status().startswith("Robot: waiting for a frame: ")
    assert run.schedule[-1] == [10, {"threshold": 20.0}]
    session.set_confidence_threshold(10.9)
    run.step()
    assert not run.result().waiting[-1] and run.schedule[-1] == [15, {"threshold": 10.9}]


def test_a_window_set_during_a_run_hides_the_frame_outside_it(session: Session) -> None:
    run = LiveRun(session, DT)
    for _ in range(5):
        run.step()
    session.set_observation_window("dust_1", 0.0, 1.0)  # dust_1 matters from phase 1.65 s
    run_to_the_end(run, steps=60 - 5)
    result = run.result()
    assert run.schedule[-1] == [5, {"windows": {"dust_1": [0.0, 1.0]}}]
    assert result.waits and result.waits[0][0] == "dust_1" and result.phase[-1] == pytest.approx(1.6)


def test_a_run_started_with_a_window_waits_for_the_frame_outside_it(session: Session) -> None:
    session.set_observation_window("dust_1", 0.0, 1.0)
    run = run_to_the_end(LiveRun(session, DT), steps=60)
    result = run.result()
    fresh = Session(n_components=MEASURED_K)  # every frame seen: the robot starts where the free run starts
    np.testing.assert_allclose(result.position[0], LiveRun(fresh, DT).stepper.position, atol=1e-12)
    assert result.waits and result.waits[0][0] == "dust_1" and result.phase[-1] == pytest.approx(1.6)


def test_the_reference_field_is_for_the_poses_given(session: Session) -> None:
    moved = {**session.poses, "dust_2": (0.4, -0.3, 0.5)}
    mask = hidden_mask(session)
    at_moved = session.reference_field(moved).evaluate(7.0, mask)[0]
    other = Session(n_components=MEASURED_K)
    other.move_frame("dust_2", x=0.4, y=-0.3, yaw=0.5)
    np.testing.assert_allclose(at_moved, other.reference_field().evaluate(7.0, mask)[0], atol=1e-12)
    assert np.abs(at_moved - session.reference_field().evaluate(7.0, mask)[0]).max() > 1e-3


def test_a_dust_area_turned_half_a_turn_gives_the_same_reference(session: Session) -> None:
    """A dust area looks the same turned by 180 degrees (its symmetry period is pi)."""
    x, y, yaw = session.poses["dust_1"]
    turned = {**session.poses, "dust_1": (x, y, yaw + math.pi)}
    mask = hidden_mask(session)
    for phase in (2.0, 3.0):
        np.testing.assert_allclose(
            session.reference_field(turned).evaluate(phase, mask)[0],
            session.reference_field().evaluate(phase, mask)[0], atol=1e-9,
        )


# -- the stop_robot record ----------------------------------------------------------------------


def one_step_record(session: Session, omega: float = 30.0) -> dict:
    session.start_robot(dt=DT, omega=omega)
    run = LiveRun(session, DT, omega)
    run.step(end=True)
    return run.record()


def test_a_one_step_run_is_a_valid_record(session: Session) -> None:
    record = one_step_record(session)
    assert record["steps"] == 1 and record["completed"] is False
    session.stop_robot(**record)
    assert session.events[-1].name == "stop_robot" and len(session.last_execution.wall_time) == 1


def test_start_robot_records_its_arguments(session: Session) -> None:
    session.start_robot(dt=0.04, omega=20.0)
    assert session.events[-1].name == "start_robot" and session.events[-1].args == {
        "dt": 0.04, "omega": 20.0, "controller": "lqr", "control_cost": 0.01
    }
    with pytest.raises(ValueError, match=r"^omega must be a finite positive number, got 0\.0$"):
        session.start_robot(dt=DT, omega=0.0)


def test_a_run_with_its_own_omega_rebuilds_with_it(session: Session) -> None:
    session.start_robot(dt=DT, omega=12.0)
    run = run_to_the_end(LiveRun(session, DT, 12.0), steps=40)
    session.stop_robot(**run.record())
    assert session.last_execution.omega == 12.0
    np.testing.assert_array_equal(session.last_execution.position, run.result().position)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"steps": True}, "stop_robot: steps must be a positive integer, got True"),
        ({"steps": 1.5}, "stop_robot: steps must be a positive integer, got 1.5"),
        ({"completed": None}, "stop_robot: completed must be True or False, got None"),
        ({"dt": 0.0}, "dt must be a finite positive number, got 0.0"),
        ({"omega": -1.0}, "omega must be a finite positive number, got -1.0"),
    ],
)
def test_a_bad_stop_robot_argument_is_refused_by_name(session: Session, change: dict, message: str) -> None:
    record = one_step_record(session)
    with pytest.raises(ValueError) as error:
        session.stop_robot(**{**record, **change})
    assert str(error.value) == message


@pytest.mark.parametrize(
    "bad_items",
    [["not a pair"], [[3, {}, "extra"]], [["a", {}]], [[3, "not a mapping"]], [[2.0, {}]]],
)
def test_a_schedule_with_a_bad_entry_is_refused(session: Session, bad_items: list) -> None:
    record = one_step_record(session)
    schedule = record["schedule"] + bad_items
    with pytest.raises(ValueError) as error:
        session.stop_robot(**{**record, "schedule": schedule})
    assert str(error.value).startswith(
        "stop_robot: schedule must be a list of [step, changes] starting at step 0, got "
    )
    assert session.events[-1].name == "start_robot"


def test_a_record_that_does_not_rebuild_says_how_it_differs(session: Session) -> None:
    session.start_robot(dt=DT)
    run = run_to_the_end(LiveRun(session, DT))
    record = run.record()
    assert record["completed"] is True
    with pytest.raises(ValueError) as error:
        session.stop_robot(**{**record, "completed": False})
    steps = record["steps"]
    assert str(error.value) == (
        f"the robot run record does not rebuild: {steps} steps (completed True) instead of {steps} (False)"
    )


def test_a_stopped_run_cannot_be_stopped_again(session: Session) -> None:
    session.stop_robot(**one_step_record(session))
    with pytest.raises(ValueError) as error:
        session.stop_robot(**one_step_record(Session()))
    assert str(error.value) == "stop_robot without a start_robot: no robot run is going on"


# -- execute's arguments ------------------------------------------------------------------------


def test_the_settling_tolerance_is_a_thousandth_of_the_demonstrations_extent(session: Session) -> None:
    extent = []
    for i in range(session.task.dim - 1):  # each output
        values = [row[1 + i] for demo in session.demoset.demos for row in demo.data]
        extent.append(max(values) - min(values))
    np.testing.assert_allclose(session.settle_tolerance(), 1e-3 * np.array(extent), rtol=1e-12)


def test_execute_takes_control_steps_of_50_ms_by_default(session: Session) -> None:
    run = session.execute(max_duration=1.0)
    assert run.dt == 0.05 and run.wall_time[1] == pytest.approx(0.05)


@pytest.mark.parametrize("tolerance", [[0.5, 0.5, 0.5, 0.5], (1e-3, 1e-3, 1e-3, 1e-3)])
def test_execute_takes_a_positive_tolerance_per_output(session: Session, tolerance) -> None:
    run = session.execute(dt=DT, tolerance=tolerance)
    assert run.completed


@pytest.mark.parametrize("tolerance", [[1e-3, 1e-3, 1e-3, 0.0], [1e-3, 1e-3, 1e-3, math.inf],
                                       [1e-3, 1e-3, math.nan, 1e-3], [1e-3, -1e-3, 1e-3, 1e-3]])
def test_execute_refuses_a_tolerance_that_is_not_positive_and_finite(session: Session, tolerance) -> None:
    with pytest.raises(ValueError, match="tolerance must be 4 positive numbers"):
        session.execute(dt=DT, tolerance=tolerance)


def test_a_frame_turned_past_its_branch_edge_keeps_the_reproductions_heading(session: Session) -> None:
    """dust_1 at 1.8 rad lies on the other branch (modulo pi) of its training yaws than of its
    default yaw: the reference follows the Session's own reproduction, which reads the yaw
    around the training yaws."""
    session.move_frame("dust_1", yaw=1.8)
    gmr, rep, mask = session.reference_field(), session.reproduction, hidden_mask(session)
    for k in (0, 50, 100):
        np.testing.assert_allclose(gmr.evaluate(session.t[k], mask)[0], rep.mean[k], atol=1e-9)


def test_a_run_rebuilds_with_the_poses_of_each_step_not_the_last_ones(session: Session) -> None:
    session.start_robot()
    assert session.events[-1].args == {  # the defaults
        "dt": 0.05, "omega": 30.0, "controller": "lqr", "control_cost": 0.01
    }
    run = LiveRun(session)
    assert run.stepper.dt == 0.05
    x, _, _ = session.poses["dust_2"]
    for k in range(120):
        if k == 40:
            session.move_frame("dust_2", x=x - 0.05)
        if k == 80:
            session.move_frame("dust_2", x=x)  # back: the last poses are the first ones
        run.step(end=k == 119)
    session.stop_robot(**run.record())
    for name, value in run.result().arrays().items():
        np.testing.assert_array_equal(getattr(session.last_execution, name), value, err_msg=name)
    assert np.abs(run.result().reference[40:80] - run.result().reference[0:1]).max() > 1e-3
