"""The robot's control loop in detail: which frame it waits for, the gate at its threshold, the
end of a run, the wait intervals and the occlusions it accepts.

Expected values are hand computations (wait intervals, occlusion checks), the model's own full
``reproduce`` (the confidences that decide a wait), or the arguments given.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from workbench.session import Session
from workbench.session.execution import (
    MAX_CONTROL_STEPS,
    RobotStepper,
    check_occlusions,
    simulate,
    wait_intervals,
)

DT = 0.05


MEASURED_K = 6


@pytest.fixture(scope="module")
def session() -> Session:
    # The waits and times below were measured on the bundled set with K = 6: pinned, so that
    # they do not depend on the task's default K.
    return Session(n_components=MEASURED_K)


def mask(session: Session, hidden: tuple[str, ...] = ()) -> np.ndarray:
    return np.array([name not in hidden for name in session.frame_names])


def confidence(
    session: Session, phase: float, hidden: tuple[str, ...] = (), poses: dict | None = None
) -> float:
    """log10 |Sigma^-1| at ``phase`` from the model's full reproduction (not the stepper's GMR)."""
    phases = np.array([phase])
    task = session.task.task_parameters(
        session.poses if poses is None else poses, phases, {n: np.zeros(1, dtype=bool) for n in hidden},
        session.demoset.reference_yaws(),
    )
    return float(session.model.reproduce(phases, task).log_precision[0]) / math.log(10.0)


def reference(session: Session, phases: np.ndarray) -> np.ndarray:
    task = session.task.task_parameters(session.poses, phases, {}, session.demoset.reference_yaws())
    return session.model.reproduce(phases, task).mean


def stepper(session: Session, start: float = 0.0, threshold: float | None = None, **kwargs) -> RobotStepper:
    """A stepper over ``(start, t_end)`` with every frame seen at the start."""
    args = dict(
        gmr=session.reference_field(), start_available=mask(session),
        time_range=(start, session.task.time_range[1]), dt=DT,
        threshold=session.confidence_threshold if threshold is None else threshold, omega=30.0,
        tolerance=session.settle_tolerance(), frame_names=session.frame_names,
        movable=np.array([n in session.movable_frames for n in session.frame_names]),
    )
    return RobotStepper(**{**args, **kwargs})


def hiding(session: Session, *hidden: str):
    return lambda phase: mask(session, hidden)


# -- which frame the robot waits for ------------------------------------------------------------


def test_with_two_frames_missing_it_waits_for_the_one_whose_return_opens_the_gate(session: Session) -> None:
    # at phase 2 s both dust areas are missing: dust_1's return alone opens the gate, dust_2's not
    th = session.confidence_threshold
    assert confidence(session, 2.0, ("dust_1", "dust_2")) < th
    assert confidence(session, 2.0, ("dust_2",)) >= th > confidence(session, 2.0, ("dust_1",))
    robot = stepper(session, start=2.0 - DT)
    assert robot.step(hiding(session, "dust_1", "dust_2"))
    assert robot.waiting and robot.awaited[-1] == ("dust_1",)
    assert robot.phase == pytest.approx(2.0 - DT)  # it held


def test_a_frame_whose_return_brings_the_confidence_exactly_to_the_threshold_opens_it(
    session: Session,
) -> None:
    gmr = session.reference_field()
    exactly = gmr.evaluate(2.0, mask(session, ("dust_2",)))[1]  # only dust_1 back: this confidence
    robot = stepper(session, start=2.0 - DT, threshold=exactly)
    robot.step(hiding(session, "dust_1", "dust_2"))
    assert robot.waiting and robot.awaited[-1] == ("dust_1",)


def test_when_no_single_return_opens_the_gate_it_waits_for_every_missing_frame(session: Session) -> None:
    th = session.confidence_threshold
    assert confidence(session, 2.0, ("dust_1",)) < th and confidence(session, 2.0, ("dust_2",)) >= th
    robot = stepper(session, start=2.0 - DT, threshold=14.5)  # above both single returns
    robot.step(hiding(session, "dust_pan", "dust_1", "dust_2"))
    assert robot.waiting and robot.awaited[-1] == ("dust_pan", "dust_1", "dust_2")


def test_a_confidence_exactly_at_the_threshold_does_not_hold_the_robot(session: Session) -> None:
    gmr = session.reference_field()
    exactly = gmr.evaluate(DT, mask(session))[1]
    robot = stepper(session, threshold=exactly)
    robot.step(hiding(session))
    assert not robot.waiting and robot.phase == pytest.approx(DT)
    higher = stepper(session, threshold=np.nextafter(exactly, math.inf))
    higher.step(hiding(session))
    assert higher.waiting and higher.phase == 0.0


def test_availability_given_as_zeros_and_ones_runs_as_flags(session: Session) -> None:
    def run(as_ints: bool):
        robot = stepper(session, start=1.0)
        for k in range(40):
            hidden = ("dust_1",) if 5 <= k < 25 else ()
            flags = mask(session, hidden)
            robot.step(lambda phase, flags=flags: flags.astype(int) if as_ints else flags)
        return robot.result()

    ints, bools = run(True), run(False)
    assert bools.waits and bools.waits[0][0] == "dust_1"
    assert ints.waits == bools.waits
    for name, value in bools.arrays().items():
        np.testing.assert_array_equal(getattr(ints, name), value, err_msg=name)
    # a gate closed with every frame seen: no frame is missing, so none is awaited
    robot = stepper(session, threshold=14.5)
    robot.step(lambda phase: mask(session).astype(int))
    assert robot.waiting and robot.awaited[-1] == ()


def test_a_frame_moved_while_the_robot_waits_changes_the_confidence_it_reports(session: Session) -> None:
    robot = stepper(session, start=2.0 - DT)
    robot.step(hiding(session, "dust_1"))
    assert robot.waiting and robot.last_confidence == pytest.approx(confidence(session, 2.0, ("dust_1",)))
    moved = {**session.poses, "dust_2": (0.3, 0.4, 0.0)}
    robot.gmr = session.reference_field(moved)
    robot.step(hiding(session, "dust_1"))
    expected = confidence(session, 2.0, ("dust_1",), poses=moved)
    assert abs(expected - confidence(session, 2.0, ("dust_1",))) > 0.01
    assert robot.last_confidence == pytest.approx(expected, abs=1e-9)


# -- the reference, the end of a run and its record ---------------------------------------------


def test_the_command_at_each_sample_is_the_reproduction_at_the_next_phase(session: Session) -> None:
    run = session.execute(dt=DT, omega=25.0)
    assert run.dt == DT and run.omega == 25.0 and not run.waiting.any()
    t_end = session.task.time_range[1]
    next_phases = np.minimum(run.phase + DT, t_end)
    assert run.reference.shape == (len(run.wall_time), 4)
    np.testing.assert_allclose(run.reference, reference(session, next_phases), atol=1e-10)


def test_a_run_ended_by_hand_is_finished_and_takes_no_further_step(session: Session) -> None:
    robot = stepper(session)
    assert robot.step(hiding(session)) and not robot.finished
    assert not robot.step(hiding(session), end=True)
    assert robot.finished and not robot.completed and robot.steps == 2
    with pytest.raises(ValueError) as error:
        robot.step(hiding(session))
    assert str(error.value) == "the run has finished; start a new one"


def test_an_aborted_run_takes_no_further_step(session: Session) -> None:
    robot = stepper(session)
    robot.step(hiding(session))
    robot.abort()
    assert robot.finished and robot.steps == 1
    with pytest.raises(ValueError, match="the run has finished"):
        robot.step(hiding(session))


def test_a_stepper_refuses_a_start_with_no_frame_seen_and_a_bad_step(session: Session) -> None:
    with pytest.raises(ValueError) as error:
        stepper(session, start_available=np.zeros(4, dtype=bool))
    assert str(error.value) == "no frame is seen at the start of the run; observe a frame first"
    with pytest.raises(ValueError, match=r"^dt must be a finite positive number, got 0\.0$"):
        stepper(session, dt=0.0)


def test_the_robot_is_settled_when_its_error_is_exactly_the_tolerance(session: Session) -> None:
    """Run once, then again with the tolerance set to the errors left at the sample the first run
    completed at: per output the larger of the position error and the velocity / omega (omega a
    power of two, so the product back is exact). The second run completes at that same sample
    (not earlier: the tolerance is smaller; not later: an error equal to it counts as settled)."""
    omega = 32.0
    first = session.execute(dt=DT, omega=omega)
    k = len(first.wall_time) - 1
    position_error = np.abs(first.position[k] - first.reference[k])
    velocity_error = np.abs(first.velocity[k]) / omega
    tight = np.maximum(position_error, velocity_error)
    assert (position_error >= velocity_error).any()  # a position error is exactly at its tolerance
    again = session.execute(dt=DT, omega=omega, tolerance=tight)
    assert again.completed and len(again.wall_time) == k + 1


# -- wait intervals (by hand) -------------------------------------------------------------------


def test_wait_intervals_by_hand() -> None:
    wall = 0.5 * np.arange(10)  # 0, 0.5, ..., 4.5
    waiting = np.array([0, 1, 1, 1, 1, 0, 1, 1, 0, 1], dtype=bool)
    awaited = [(), ("a",), ("a", "b"), ("a", "b"), ("a",), (), ("b",), ("b",), ("a",), ("a",)]
    # "a": samples 1-4 (resumed at sample 5) and 9 (the last); "b": 2-3 (inside a's) and 6-7;
    # sample 8 awaits "a" but does not wait
    assert wait_intervals(wall, waiting, awaited, ("fixed", "a", "b")) == [
        ("a", (0.5, 2.5)), ("b", (1.0, 2.0)), ("b", (3.0, 4.0)), ("a", (4.5, 4.5)),
    ]


def test_wait_intervals_that_start_together_are_in_name_order() -> None:
    wall = 0.5 * np.arange(4)
    waiting = np.array([0, 1, 1, 0], dtype=bool)
    awaited = [(), ("pan", "area"), ("pan", "area"), ()]
    assert wait_intervals(wall, waiting, awaited, ("robot", "pan", "area")) == [
        ("area", (0.5, 1.5)), ("pan", (0.5, 1.5)),
    ]


# -- occlusions ---------------------------------------------------------------------------------


def test_occlusions_are_checked_into_arrays_of_intervals(session: Session) -> None:
    names, movable = session.frame_names, session.movable_frames
    checked = check_occlusions({"dust_1": [(1, 2), (3.0, math.inf)], "dust_2": [], "dust_pan": [(2.0, 2.0)]},
                               names, movable)
    np.testing.assert_array_equal(checked["dust_1"], [[1.0, 2.0], [3.0, math.inf]])
    assert checked["dust_2"].shape == (0, 2)
    np.testing.assert_array_equal(checked["dust_pan"], [[2.0, 2.0]])  # a single instant
    assert check_occlusions(None, names, movable) == {}


FINITE = "w0 must be finite and w1 finite or inf"


@pytest.mark.parametrize(
    ("occlusions", "message"),
    [
        ({"dust_1": [(None, 2.0)]}, f"occlusion (nan, 2.0) of 'dust_1': {FINITE}"),
        ({"dust_1": [(1.0, -math.inf)]}, f"occlusion (1.0, -inf) of 'dust_1': {FINITE}"),
        ({"dust_1": [(1.0, 2.0, 3.0, 4.0)]}, "occlusions of 'dust_1' must be a list of (w0, w1) pairs, e.g. "
         "[(1.0, 6.0)]; got [(1.0, 2.0, 3.0, 4.0)]"),
        ([("dust_1", 1, 2)], "occlusions must map frame names to lists of (w0, w1) wall-time intervals, e.g. "
         "{'dust_pan': [(1.0, 6.0)]}; got [('dust_1', 1, 2)]"),
    ],
)
def test_a_bad_occlusion_is_refused_with_what_is_wrong(session: Session, occlusions, message: str) -> None:
    with pytest.raises(ValueError) as error:
        check_occlusions(occlusions, session.frame_names, session.movable_frames)
    assert str(error.value) == message


def test_the_occlusion_example_of_a_task_without_movable_frames_names_a_frame() -> None:
    with pytest.raises(ValueError) as error:
        check_occlusions([1, 2], ("robot",), ())
    assert str(error.value).startswith(
        "occlusions must map frame names to lists of (w0, w1) wall-time intervals, e.g. {'frame': "
    )


def test_two_occlusions_of_one_frame_make_two_waits(session: Session) -> None:
    # dust_1 matters from phase 1.65 s to 4.1 s: unseen at wall 1.0-2.0 and 2.6-3.6 s
    run = session.execute({"dust_1": [(1.0, 2.0), (2.6, 3.6)]}, dt=DT)
    assert run.completed
    assert [name for name, _ in run.waits] == ["dust_1", "dust_1"]
    (first, second) = [span for _, span in run.waits]
    assert first[0] == pytest.approx(1.6) and first[1] == pytest.approx(2.05)  # seen again after 2.0
    assert second[0] == pytest.approx(2.6) and second[1] == pytest.approx(3.65)


def test_the_robot_starts_where_the_frames_seen_at_the_start_put_it(session: Session) -> None:
    start = reference(session, np.array([0.0]))[0]  # every frame seen at phase 0 and wall time 0
    occluded_later = session.execute({"dust_1": [(0.5, 1.0)]}, dt=DT, max_duration=0.2)
    np.testing.assert_allclose(occluded_later.position[0], start, atol=1e-12)
    windowed = Session(n_components=MEASURED_K)
    windowed.set_observation_window("dust_1", 0.0, 5.0)  # seen at phase 0, not at the end
    run = windowed.execute(dt=DT, max_duration=0.2)
    np.testing.assert_allclose(run.position[0], start, atol=1e-12)


def test_a_run_may_take_exactly_the_most_control_steps(session: Session) -> None:
    most = MAX_CONTROL_STEPS * DT
    run = session.execute(dt=DT, max_duration=most)  # allowed; it completes long before
    assert run.completed
    with pytest.raises(ValueError, match="is more than 1000000 control steps"):
        session.execute(dt=DT, max_duration=most + DT)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.0}, "dt must be a finite positive number, got 0.0"),
        ({"max_duration": -1.0}, "max_duration must be a finite positive number, got -1.0"),
    ],
)
def test_simulate_names_a_bad_argument(session: Session, kwargs: dict, message: str) -> None:
    args = dict(
        frame_names=session.frame_names, movable=mask(session, ("robot",)),
        time_range=session.task.time_range, dt=DT, max_duration=5.0,
        threshold=session.confidence_threshold, omega=30.0, tolerance=session.settle_tolerance(),
    )
    with pytest.raises(ValueError) as error:
        simulate(session.reference_field(), session.observed_at(), {}, **{**args, **kwargs})
    assert str(error.value) == message


def test_the_confidences_are_those_of_the_reproduction(session: Session) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run = session.execute({"dust_1": [(1.0, 2.0)]}, dt=DT)
    k = int(np.flatnonzero(run.waiting)[0])
    assert run.confidence[k] == pytest.approx(confidence(session, run.phase[k] + DT, ("dust_1",)), abs=1e-9)
    assert run.confidence[k] < run.threshold
