"""A live robot run (what the browser drives): fed the Session's state one step at a time,
recorded as start_robot / stop_robot events, rebuilt by replay."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rerun.chunk import RrdReader

from workbench.recording import record, replay, stop_recording
from workbench.session import Session
from workbench.session.robot import LiveRun, waiting_status

DT = 0.05
UNTICK, TICK = 30, 90  # control steps at which the user unticks and ticks the frame again


@pytest.fixture
def session() -> Session:
    return Session()


def dust_area(session: Session) -> str:
    return next(f.name for f in session.task.frames if f.glyph.name == "dust_area")


def drive(
    session: Session, frame: str, moves: dict[int, float] | None = None, toggle: bool = True
) -> LiveRun:
    """Run live, unticking ``frame`` before step UNTICK and ticking it before step TICK (unless
    not ``toggle``) through the Session's own operations (as the checkbox does); ``moves``
    {step: dx} moves it."""
    session.start_robot(dt=DT)
    run = LiveRun(session, DT)
    statuses = []
    while True:
        k = run.stepper.steps
        if toggle and k == UNTICK:
            session.set_observed(frame, False)
        if toggle and k == TICK:
            session.set_observed(frame, True)
        if moves and k in moves:
            x, _, _ = session.poses[frame]
            session.move_frame(frame, x=x + moves[k])
        going = run.step()
        statuses.append(run.status())
        if not going:
            break
    session.stop_robot(**run.record())
    run.statuses = statuses
    return run


def test_unticking_a_frame_during_a_run_is_an_occlusion_from_that_step(session: Session) -> None:
    frame = dust_area(session)
    live = drive(session, frame).result()
    session_run = session.execute({frame: [(UNTICK * DT, (TICK - 1) * DT)]}, dt=DT)
    assert live.completed and live.waits and live.waits[0][0] == frame
    for name, value in session_run.arrays().items():
        np.testing.assert_allclose(getattr(live, name), value, atol=1e-12, err_msg=name)


def test_the_status_says_which_frame_it_waits_for_and_the_confidence(session: Session) -> None:
    frame = dust_area(session)
    run = drive(session, frame)
    result = run.result()
    k = int(np.flatnonzero(result.waiting)[0])
    expected = (f"waiting for {frame}: log10 precision {result.confidence[k]:.1f} "
                f"< gate {session.confidence_threshold:.1f}")
    assert run.statuses[k] == f"Robot: {expected}"
    assert run.statuses[-1] == f"Robot: completed in {result.duration:.2f} s."
    assert waiting_status(run.stepper) is None


def test_the_run_is_in_the_event_log_and_rebuilds(session: Session) -> None:
    frame = dust_area(session)
    run = drive(session, frame, moves={150: -0.02})
    names = [event.name for event in session.events]
    assert names == ["start_robot", "set_observed", "set_observed", "move_frame", "stop_robot"]
    stop = session.events[-1]
    json.dumps(stop.args)  # JSON-ready
    assert stop.args["steps"] == len(run.result().wall_time) and stop.args["completed"] is True
    assert [step for step, _ in stop.args["schedule"]] == [0, UNTICK, TICK, 150]
    rebuilt = session.last_execution
    for name, value in run.result().arrays().items():
        np.testing.assert_array_equal(getattr(rebuilt, name), value, err_msg=name)


def test_moving_a_frame_during_a_run_changes_the_reference_from_then_on(session: Session) -> None:
    frame = session.movable_frames[0]
    still = LiveRun(session, DT)
    while still.step():
        pass
    moved = drive(session, frame, moves={150: -0.03}, toggle=False).result()
    reference = still.result().reference
    np.testing.assert_array_equal(moved.reference[:150], reference[:150])
    assert np.abs(moved.reference[150:] - reference[150:]).max() > 0.01


def test_replay_rebuilds_a_browser_run(session: Session, tmp_path) -> None:
    folder = record(session, sessions_dir=tmp_path, rrd=False)
    frame = dust_area(session)
    live = drive(session, frame).result()
    stop_recording(folder)
    replayed = replay(folder)
    assert [e.name for e in replayed.events][-1] == "stop_robot"
    for name, value in live.arrays().items():
        np.testing.assert_array_equal(getattr(replayed.last_execution, name), value, err_msg=name)
    assert replayed.observed == session.observed


def scalar_rows(path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(wall_time stamps in s, values) of a scalar entity of an .rrd, read with rerun's reader."""
    reader = RrdReader(path)
    stamps, values = [], []
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        column = next(n for n in batch.schema.names if n.endswith("Scalars:scalars"))
        stamps.append(batch.column("wall_time").to_numpy().astype("int64") / 1e9)
        values.extend(v[0] for v in batch.column(column).to_pylist())
    return np.concatenate(stamps), np.array(values)


def test_the_run_is_in_the_rrd_on_the_wall_time_timeline(session: Session, tmp_path) -> None:
    folder = record(session, sessions_dir=tmp_path, rrd=True, threaded=False)
    live = drive(session, dust_area(session)).result()
    stop_recording(folder)
    stamps, phase = scalar_rows(folder / "session.rrd", "/robot/phase")
    np.testing.assert_allclose(phase, live.phase)
    np.testing.assert_allclose(np.diff(stamps), DT, atol=1e-6)  # one row per control step
    _, waiting = scalar_rows(folder / "session.rrd", "/robot/waiting")
    np.testing.assert_array_equal(waiting, live.waiting.astype(float))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ({"steps": 0}, "steps must be a positive integer"),
        ({"completed": "yes"}, "completed must be True or False"),
        ({"schedule": []}, "schedule must be a list"),
        ({"schedule": [[3, {}]]}, "starting at step 0"),
        ({"steps": 5}, "does not rebuild"),
    ],
)
def test_a_bad_stop_record_is_refused(session: Session, args: dict, message: str) -> None:
    session.start_robot(dt=DT)
    run = LiveRun(session, DT)
    while run.step():
        pass
    events = len(session.events)
    with pytest.raises(ValueError, match=message):
        session.stop_robot(**{**run.record(), **args})
    assert len(session.events) == events and session.last_execution is None


def test_stop_without_start_is_refused(session: Session) -> None:
    with pytest.raises(ValueError, match="without a start_robot"):
        session.stop_robot(dt=DT, omega=30.0, steps=1, completed=False, schedule=[[0, {}]])
    with pytest.raises(ValueError, match="dt must be a finite positive number"):
        session.start_robot(dt=0.0)


def entity_rows(path, entity: str, suffix: str) -> list:
    """The values of the column ending in ``suffix`` of ``entity``'s non-static rows in an .rrd."""
    reader = RrdReader(path)
    values = []
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        column = next(n for n in batch.schema.names if n.endswith(suffix))
        values.extend(batch.column(column).to_pylist())
    return values


def test_the_rrd_has_the_gains_the_controller_and_the_push_of_an_lqr_run(session: Session, tmp_path) -> None:
    folder = record(session, sessions_dir=tmp_path, rrd=True, threaded=False)
    session.start_robot(dt=DT, controller="lqr")
    run = LiveRun(session, DT, controller="lqr")
    for k in range(60):
        if k == 20:
            run.push([0.3, 0.0, 0.0, 0.0])
        run.step(end=k == 59)
    session.stop_robot(**run.record())
    live = run.result()
    stop_recording(folder)
    rrd = folder / "session.rrd"
    _, log_kp = scalar_rows(rrd, "/robot/log10_stiffness")
    np.testing.assert_allclose(log_kp, np.linalg.slogdet(live.stiffness)[1] / np.log(10.0), rtol=1e-12)
    stiffness = np.array(entity_rows(rrd, "/robot/gains", "stiffness"), dtype=float)
    np.testing.assert_array_equal(stiffness.reshape(live.stiffness.shape), live.stiffness)
    damping = np.array(entity_rows(rrd, "/robot/gains", "damping"), dtype=float)
    np.testing.assert_array_equal(damping.reshape(live.damping.shape), live.damping)
    (text,) = entity_rows(rrd, "/robot/controller", "TextLog:text")
    assert text == ["controller lqr (control cost r = 0.01)"]
    vectors = entity_rows(rrd, "/world/robot/push", "Arrows3D:vectors")
    assert len(vectors) == 1 and np.linalg.norm(vectors[0]) > 0
