"""The robot run with the LQR controller: it follows the optimal tracking of the reproduction,
holds still (with the current step's stationary gains) while it waits for an occluded frame,
resumes from its actual state, and returns from a push along the demonstrated variability where
the spring-damper returns straight.

Expected values come from ``lqr_tracking`` of the model's own full ``reproduce`` over the run's
phase grid (itself tested against the batch least-squares optimum), from
``stationary_gains`` (scipy's discrete Riccati solver), and from hand reasoning on a diagonal
covariance.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from workbench.model import lqr_tracking
from workbench.model.control import spring_damper_gains, stationary_gains
from workbench.session import Session
from workbench.session.execution import RobotStepper, phase_grid
from workbench.session.robot import LiveRun

DT = 0.05


@pytest.fixture(scope="module")
def session() -> Session:
    return Session()


def reproduce(session: Session, phases: np.ndarray, hidden: tuple[str, ...] = ()):
    available = {name: np.zeros(len(phases), dtype=bool) for name in hidden}
    task = session.task.task_parameters(
        session.poses, phases, available=available, reference_yaws=session.demoset.reference_yaws()
    )
    return session.model.reproduce(phases, task)


def test_a_free_lqr_run_is_the_optimal_tracking_and_ends_at_the_reproductions_end(session: Session) -> None:
    run = session.execute(dt=DT)  # the default controller
    assert run.controller == "lqr" and run.completed and not run.waiting.any()
    phases = phase_grid(session.task.time_range, DT)
    n = len(phases)
    np.testing.assert_allclose(run.phase[:n], phases, atol=1e-12)
    tr = lqr_tracking(reproduce(session, phases), dt=DT, control_cost=1e-2)
    np.testing.assert_allclose(run.position[:n], tr.path, atol=1e-9)
    np.testing.assert_allclose(run.velocity[:n], tr.velocity, atol=1e-9)
    np.testing.assert_allclose(run.stiffness[:n - 1], tr.stiffness, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(run.damping[:n - 1], tr.damping, rtol=1e-9, atol=1e-6)
    # after the horizon it holds the end with the stationary gains of the last step's cost
    end = reproduce(session, phases[-1:])
    kp, kv = stationary_gains(end.covariance[0], DT, 1e-2)
    np.testing.assert_allclose(run.stiffness[n:], np.broadcast_to(kp, run.stiffness[n:].shape), rtol=1e-12)
    np.testing.assert_allclose(run.reference[n - 1:], np.tile(end.mean[0], (len(run.reference) - n + 1, 1)))
    assert np.all(np.abs(run.position[-1] - end.mean[0]) <= session.settle_tolerance())
    assert run.phase[-1] == session.task.time_range[1]
    # stiff where the demonstrations agree: log |Kp| follows the precision along the movement
    log_precision = reproduce(session, phases).log_precision[:n - 2]
    log_kp = np.linalg.slogdet(tr.stiffness[:n - 2])[1]
    assert np.corrcoef(log_precision, log_kp)[0, 1] > 0.5


def test_an_lqr_run_waits_still_for_an_occluded_frame_and_resumes_from_its_state(session: Session) -> None:
    frame = next(f.name for f in session.task.frames if f.glyph.name == "dust_area")
    w0, w1 = 1.0, 6.0
    run = session.execute({frame: [(w0, w1)]}, dt=DT)
    assert run.completed and run.waits and run.waits[0][0] == frame
    waiting = np.flatnonzero(run.waiting)
    start, resume = int(waiting[0]), int(waiting[-1]) + 1
    assert np.all(run.waiting[start:resume]) and not run.waiting[resume:].any()
    assert w0 <= run.wall_time[start] and run.wall_time[resume] == pytest.approx(w1 + DT)
    # it holds the point where the wait began, with the stationary gains of the current step's
    # cost without the frame, and comes to rest there
    held = np.broadcast_to(run.position[start], (resume - start, 4))
    np.testing.assert_array_equal(run.reference[start:resume], held)
    phase = run.phase[start]
    cov = reproduce(session, np.array([phase]), (frame,)).covariance[0]
    kp, kv = stationary_gains(cov, DT, 1e-2)
    np.testing.assert_allclose(run.stiffness[start], kp, rtol=1e-12)
    np.testing.assert_allclose(run.damping[start], kv, rtol=1e-12)
    assert np.abs(run.velocity[resume - 1]).max() < 1e-6
    assert np.abs(run.position[resume - 1] - run.position[start]).max() < 1e-3
    np.testing.assert_array_equal(run.phase[start:resume + 1], phase)
    # softer without the frame than with it at the same phase
    seen = reproduce(session, np.array([phase])).covariance[0]
    assert np.linalg.slogdet(kp)[1] < np.linalg.slogdet(stationary_gains(seen, DT, 1e-2)[0])[1]
    # from the resume on: the optimal tracking of the rest of the movement from the actual state
    phases = phase_grid(session.task.time_range, DT)
    k = int(np.argmin(np.abs(phases - phase)))
    rest = lqr_tracking(reproduce(session, phases[k:]), dt=DT, control_cost=1e-2,
                        start=run.position[resume], velocity=run.velocity[resume])
    m = len(rest.path)
    np.testing.assert_allclose(run.position[resume:resume + m], rest.path, atol=1e-9)
    end = reproduce(session, phases[-1:]).mean[0]
    assert np.all(np.abs(run.position[-1] - end) <= session.settle_tolerance())


class StillField:
    """A reference that stands at the origin with covariance ``diag(variances)`` at every phase
    (one frame, always seen): the LQR's axes do not interact, so each is a 1-D problem."""

    def __init__(self, variances: np.ndarray) -> None:
        self.variances = np.asarray(variances, dtype=float)
        self.n_outputs = len(self.variances)

    def evaluate(self, t: float, available: np.ndarray) -> tuple[np.ndarray, float]:
        return np.zeros(self.n_outputs), float(-np.log10(self.variances).sum())

    def reproduce(self, phases: np.ndarray, available: np.ndarray) -> SimpleNamespace:
        n = len(phases)
        cov = np.broadcast_to(np.diag(self.variances), (n, self.n_outputs, self.n_outputs))
        return SimpleNamespace(mean=np.zeros((n, self.n_outputs)), covariance=cov)


def pushed(controller: str, kick: np.ndarray, push_at: int = 10, steps: int = 120) -> np.ndarray:
    field = StillField([1e-4, 1e-2])  # axis 1 varies 100 times more (10 times the spread)
    stepper = RobotStepper(
        field, np.ones(1, dtype=bool), (0.0, 20.0), 0.02, -10.0, 30.0, np.full(2, 1e-9), ("frame",),
        np.zeros(1, dtype=bool), controller=controller,
    )
    for k in range(steps):
        if k == push_at:
            stepper.push(kick)
        stepper.step(lambda phase: np.ones(1, dtype=bool))
    run = stepper.result()
    assert run.pushes == [(pytest.approx(push_at * 0.02), tuple(kick))]
    return run


def test_after_a_push_the_lqr_gives_way_along_the_variance_and_the_spring_damper_returns_straight() -> None:
    kick = np.array([0.5, 0.5])  # equal along the precise axis 0 and the loose axis 1
    spring = pushed("spring_damper", kick)
    lqr = pushed("lqr", kick)
    after = slice(11, 120)
    for run in (spring, lqr):
        np.testing.assert_array_equal(run.position[:10], 0.0)  # at rest on the reference until then
        np.testing.assert_allclose(run.velocity[10], kick)  # the kick shows at its sample
    # the spring-damper is isotropic: the error stays along the kick, a straight line back
    np.testing.assert_allclose(spring.position[after, 0], spring.position[after, 1], rtol=1e-12)
    kp, kd = spring_damper_gains(30.0, 2)
    np.testing.assert_array_equal(spring.stiffness[0], kp)
    # the LQR is stiff along the precise axis and compliant along the loose one: the same kick
    # carries it further along axis 1, and the error turns towards axis 1 as it returns
    # (per axis, far from the horizon, the continuous-time limit is Kp = sqrt(q / r) and
    # Kv = sqrt(2 Kp): 100 and 14.1 on the loose axis, where dt sqrt(Kp) = 0.2 is small)
    assert lqr.stiffness[20, 1, 1] == pytest.approx(100.0, rel=0.2)
    assert lqr.damping[20, 1, 1] == pytest.approx(math.sqrt(200.0), rel=0.2)
    assert lqr.stiffness[20, 0, 0] > 5 * lqr.stiffness[20, 1, 1]
    assert lqr.stiffness[20, 0, 1] == lqr.stiffness[20, 1, 0] == 0.0
    excursion = np.abs(lqr.position[after]).max(axis=0)
    assert excursion[1] > 2 * excursion[0]
    ratio = np.abs(lqr.position[after, 1]) / np.maximum(np.abs(lqr.position[after, 0]), 1e-300)
    assert ratio[10] > ratio[0] and ratio[30] > ratio[10]
    # both come back (the LQR more slowly along the loose axis)
    assert np.abs(spring.position[-1]).max() < 1e-6
    assert np.abs(lqr.position[-1]).max() < 0.3 * excursion[1]


def test_a_push_in_a_dust_run_is_recorded_and_each_controller_returns_its_way(session: Session) -> None:
    kick = (0.3, -0.2, 0.0, 0.0)
    for controller in ("spring_damper", "lqr"):
        free = session.execute(dt=DT, controller=controller)
        run = session.execute(dt=DT, controller=controller, push=(2.0, kick))
        assert run.completed and run.pushes == [(2.0, kick)]
        k = 40
        np.testing.assert_allclose(run.velocity[k] - free.velocity[k], kick, atol=1e-12)
        np.testing.assert_allclose(run.position[:k + 1], free.position[:k + 1], atol=1e-12)
        deviation = run.position[k + 1:k + 40] - free.position[k + 1:k + 40]
        # the deviation's part across the kick (x, y)
        turn = np.abs(deviation[:, 0] * kick[1] - deviation[:, 1] * kick[0]) / math.hypot(*kick[:2])
        if controller == "spring_damper":  # the linear, isotropic loop: along the kick
            assert turn.max() < 1e-9
        else:  # the precision turns the return away from the kick's direction
            assert turn.max() > 1e-3 * np.linalg.norm(deviation, axis=1).max()


def test_a_live_lqr_run_with_a_push_and_an_occlusion_rebuilds_exactly() -> None:
    session = Session()
    session.start_robot(dt=DT, controller="lqr")
    run = LiveRun(session, DT, controller="lqr")
    for k in range(200):
        if k == 15:
            run.push([0.2, 0.0, 0.1, 0.0])
        if k == 30:
            session.set_observed("dust_1", False)
        if k == 90:
            session.set_observed("dust_1", True)
        if not run.step(end=k == 199):
            break
    session.stop_robot(**run.record())
    assert session.events[-1].args["controller"] == "lqr"
    rebuilt = session.last_execution
    assert rebuilt.controller == "lqr" and rebuilt.pushes == run.result().pushes
    for name, value in run.result().arrays().items():
        np.testing.assert_array_equal(getattr(rebuilt, name), value, err_msg=name)


def test_a_record_from_before_the_lqr_rebuilds_as_the_spring_damper() -> None:
    session = Session()
    session.start_robot(dt=DT, controller="spring_damper")
    run = LiveRun(session, DT, controller="spring_damper")
    for k in range(20):
        run.step(end=k == 19)
    record = run.record()
    del record["controller"], record["control_cost"]
    session.stop_robot(**record)
    assert session.last_execution.controller == "spring_damper"
    np.testing.assert_array_equal(session.last_execution.position, run.result().position)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"controller": "pid"}, r"controller must be one of \('lqr', 'spring_damper'\), got 'pid'"),
        ({"control_cost": 0.0}, "control_cost must be a finite positive number, got 0.0"),
        ({"control_cost": "1"}, "control_cost must be a positive number, got '1'"),
        ({"push": (1.0,)}, r"push must be \(wall_time, velocity_kick\)"),
        ({"push": (-1.0, [0, 0, 0, 0])}, "the wall time must be a finite number of seconds >= 0"),
        ({"push": (math.nan, [0, 0, 0, 0])}, "the wall time must be a finite number"),
        ({"push": (1.0, [0, 0])}, r"velocity kick must be 4 finite numbers \(one per output\)"),
        ({"push": (1.0, [0, 0, math.inf, 0])}, "velocity kick must be 4 finite numbers"),
    ],
)
def test_bad_controller_arguments_are_value_errors(session: Session, kwargs: dict, message: str) -> None:
    events = len(session.events)
    with pytest.raises(ValueError, match=message):
        session.execute(**kwargs)
    assert len(session.events) == events


def test_a_plan_made_where_nothing_is_seen_at_the_current_phase_still_tracks() -> None:
    """From step 25 on the frame is not seen at phase 0.5 (the robot's phase then) but is at
    every other: the step still moves (the gate looks at the next phase) and the plan from there
    costs ``x_k`` with any frame (it is given, its cost a constant)."""
    field = StillField([1e-4, 1e-2])
    stepper = RobotStepper(
        field, np.ones(1, dtype=bool), (0.0, 2.0), 0.02, -10.0, 30.0, np.full(2, 1e-9), ("frame",),
        np.zeros(1, dtype=bool),
    )

    def seen(step: int):
        return lambda phase: np.array([not (step >= 25 and abs(phase - 0.5) < 1e-9)])

    for k in range(40):
        if k == 20:
            stepper.push([0.2, 0.2])
        stepper.step(seen(stepper.steps))
    run = stepper.result()
    assert run.phase[25] == pytest.approx(0.5) and not run.waiting.any()
    assert stepper.tracker.plans == 2  # at the start, and at step 25 (the availability changed)
    # the plan from step 25 is the optimal tracking from the state there
    rest = lqr_tracking(field.reproduce(np.arange(25, 101), None), dt=0.02, control_cost=1e-2,
                        start=run.position[25], velocity=run.velocity[25])
    np.testing.assert_allclose(run.position[25:40], rest.path[:15], atol=1e-12)
