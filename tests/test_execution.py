"""Session.execute on the dust task: a simulated robot that waits for an occluded frame.

Expected values come from independent paths: the model's full ``reproduce`` over the run's phase
grid (computed here from ``dt``), the spring-damper's closed-form step response, and the demos.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.model.control import step_response
from workbench.session import Session
from workbench.session.execution import DEFAULT_OMEGA, RobotStepper

DT = 0.05


@pytest.fixture(scope="module")
def session() -> Session:
    return Session()


def dust_area(session: Session) -> str:
    """The first dust area (its importance peaks early in the movement)."""
    return next(f.name for f in session.task.frames if f.glyph.name == "dust_area")


def phase_grid(session: Session, n: int) -> np.ndarray:
    """``min(t_start + k dt, t_end)`` for ``k < n``: the phases of a run that never waits."""
    t_start, t_end = session.task.time_range
    return np.minimum(t_start + DT * np.arange(n), t_end)


def reproduce(session: Session, phases: np.ndarray, hidden: tuple[str, ...] = ()):
    """The model's own full reproduction at ``phases`` (not the execution's per-step GMR)."""
    available = {name: np.zeros(len(phases), dtype=bool) for name in hidden}
    task = session.task.task_parameters(
        session.poses, phases, available=available, reference_yaws=session.demoset.reference_yaws()
    )
    return session.model.reproduce(phases, task)


def first_gated_phase(session: Session, hidden: str) -> float:
    """The first phase of the ``dt`` grid at which the gate closes with ``hidden`` not seen."""
    phases = phase_grid(session, round(session.task.duration / DT) + 1)
    log10 = reproduce(session, phases, (hidden,)).log_precision / math.log(10.0)
    gated = np.flatnonzero(log10 < session.confidence_threshold)
    assert gated.size, f"hiding {hidden} never closes the gate"
    return float(phases[gated[0]])


def demo_extent(session: Session) -> np.ndarray:
    outputs = np.concatenate([demo.data[:, 1:] for demo in session.demoset.demos])
    return outputs.max(axis=0) - outputs.min(axis=0)


def test_free_run_follows_the_reproduction_within_the_spring_damper_bound(session: Session) -> None:
    events, versions = len(session.events), session.versions
    run = session.execute(dt=DT, controller="spring_damper")
    assert len(session.events) == events and session.versions == versions  # a pure computation
    assert run.completed and not run.waiting.any() and run.waits == []
    n = len(run.wall_time)
    np.testing.assert_allclose(run.wall_time, DT * np.arange(n), atol=1e-12)
    phases = phase_grid(session, n)
    np.testing.assert_allclose(run.phase, phases, atol=1e-12)
    reference = reproduce(session, phases).mean  # R(s_n)
    # The command over step k is R(s_{k+1}); the robot starts at rest at R(s_0). A unit jump of
    # the command leaves the error g(tau) = (1 + w tau) exp(-w tau) after tau, so at sample n
    # x_n - R(s_n) = -sum_{k<n} Delta_k g((n - k) dt), Delta_k the command's k-th jump.
    commands = np.vstack([reference[:1], reference[1:]])  # c_{-1} = R(s_0), c_k = R(s_{k+1})
    jumps = np.diff(commands, axis=0)  # Delta_k, k = 0..n-2
    lags = np.arange(1, n)[:, None] - np.arange(n - 1)[None, :]  # (n - k) for samples 1..n-1
    kernel = np.where(lags > 0, step_response(lags * DT, DEFAULT_OMEGA), 0.0)
    expected = reference[1:] - kernel @ jumps
    np.testing.assert_allclose(run.position[1:], expected, atol=1e-9)
    # the bound: |x_n - R(s_n)| <= sum_k |Delta_k| g((n - k) dt), g > 0
    dims = list(session.task.position_dims)
    error = np.linalg.norm(run.position[:, dims] - reference[:, dims], axis=1)
    bound = kernel @ np.linalg.norm(jumps[:, dims], axis=1)
    assert np.all(error[1:] <= bound + 1e-9)
    # the reproduction's fastest stretch (a quick swing between two targets) sets the bound;
    # slower, a reference moving at u is followed 2 u / omega behind
    assert bound.max() < 0.06  # metres: "within a few centimetres"
    tolerance = 1e-3 * demo_extent(session)
    assert np.all(np.abs(run.position[-1] - reference[-1]) <= tolerance)
    assert run.phase[-1] == session.task.time_range[1]


def test_an_occlusion_shortly_before_its_phase_makes_the_robot_wait_still(session: Session) -> None:
    frame = dust_area(session)
    gated = first_gated_phase(session, frame)
    w0, w1 = gated - 0.6, 6.0
    run = session.execute({frame: [(w0, w1)]}, dt=DT, controller="spring_damper")
    assert run.completed
    # it moves as in a free run up to the last confident phase, then holds there ...
    start = round((gated - DT) / DT)  # the sample whose next phase is the gated one
    assert not run.waiting[:start].any()
    assert run.phase[start] == pytest.approx(gated - DT)
    resume = round(w1 / DT) + 1  # the occlusion is closed: still unseen at w1
    assert run.waiting[start:resume].all() and not run.waiting[resume:].any()
    assert run.waits == [(frame, (pytest.approx(start * DT), pytest.approx(resume * DT)))]
    np.testing.assert_array_equal(run.phase[start:resume + 1], run.phase[start])
    # ... still: the command is frozen, so the robot comes to rest on it; its velocity decays as
    # (v0 - w (v0 + w e0) tau) exp(-w tau): below 1e-6 of |v0| + w |e0| after tau = 20 / w
    settle = start + math.ceil(20.0 / DEFAULT_OMEGA / DT)
    assert np.abs(run.velocity[settle:resume]).max() < 1e-4
    assert np.ptp(run.position[settle:resume], axis=0).max() < 1e-5
    # ... and every waiting sample lies inside the occlusion
    assert np.all((run.wall_time[run.waiting] >= w0) & (run.wall_time[run.waiting] <= w1))
    # once seen again it finishes where a free run ends, later by the wait
    free = session.execute(dt=DT, controller="spring_damper")
    np.testing.assert_allclose(run.position[-1], free.position[-1], atol=1e-3 * demo_extent(session).max())
    assert run.duration == pytest.approx(free.duration + (resume - start) * DT, abs=2 * DT)


def test_an_occlusion_that_ends_before_the_frame_matters_costs_no_wait(session: Session) -> None:
    frame = dust_area(session)
    gated = first_gated_phase(session, frame)
    run = session.execute({frame: [(0.0, gated - 0.5)]}, dt=DT)
    assert run.completed and run.waits == [] and not run.waiting.any()


def test_an_occlusion_that_never_ends_stops_at_max_duration(session: Session) -> None:
    frame = dust_area(session)
    gated = first_gated_phase(session, frame)
    run = session.execute({frame: [(1.0, math.inf)]}, dt=DT)
    assert not run.completed
    assert run.duration == pytest.approx(3.0 * session.task.duration)
    assert run.waiting[-1] and run.phase[-1] == pytest.approx(gated - DT)
    assert run.waits == [(frame, (pytest.approx(gated - DT), pytest.approx(3.0 * session.task.duration)))]
    assert run.confidence[-1] < run.threshold == session.confidence_threshold
    short = session.execute({frame: [(1.0, math.inf)]}, dt=DT, max_duration=4.0)
    assert not short.completed and short.duration == pytest.approx(4.0)


def test_a_frame_hidden_in_the_session_is_never_seen(session: Session) -> None:
    frame = dust_area(session)
    session.set_observed(frame, False)
    try:
        run = session.execute(dt=DT, max_duration=5.0)
    finally:
        session.set_observed(frame, True)
    assert not run.completed and run.waits[0][0] == frame


def test_a_stepper_fed_the_availability_by_hand_runs_as_execute(session: Session) -> None:
    """The live (browser) path: one step at a time, the frame unticked at step 30, back at 90."""
    frame = dust_area(session)
    j = session.frame_names.index(frame)
    observed = session.observed_at()
    stepper = RobotStepper(
        session.reference_field(), observed(0.0), session.task.time_range, DT,
        session.confidence_threshold, DEFAULT_OMEGA, 1e-3 * demo_extent(session),
        session.frame_names, np.array([n in session.movable_frames for n in session.frame_names]),
    )

    def seen(step: int):
        def available(phase: float) -> np.ndarray:
            mask = observed(phase)
            mask[j] = mask[j] and not 30 <= step <= 90
            return mask
        return available

    while stepper.step(seen(stepper.steps)):
        pass
    live = stepper.result()
    run = session.execute({frame: [(30 * DT, 90 * DT)]}, dt=DT)
    assert live.completed and live.waits
    for name, value in run.arrays().items():
        np.testing.assert_allclose(getattr(live, name), value, err_msg=name)
    assert live.waits == run.waits


@pytest.mark.parametrize("fusion", ["components", "frames"])
@pytest.mark.parametrize("covariance", ["paper", "moment"])
def test_the_per_step_reference_is_the_models_reproduction(
    session: Session, fusion: str, covariance: str
) -> None:
    session.refit(fusion=fusion, covariance=covariance)
    try:
        gmr = session.reference_field()
        phases = np.array([0.0, 2.5, 5.0, 7.5, 10.0])
        for hidden in ((), ("dust_pan",), (dust_area(session),), ("dust_pan", "dust_2")):
            rep = session.model.reproduce(
                phases,
                session.task.task_parameters(
                    session.poses, phases, {n: np.zeros(5, dtype=bool) for n in hidden},
                    session.demoset.reference_yaws(),
                ),
                fusion=fusion, covariance=covariance,
            )
            mask = np.array([n not in hidden for n in session.frame_names])
            for n, phase in enumerate(phases):
                mean, log10 = gmr.evaluate(phase, mask)
                np.testing.assert_allclose(mean, rep.mean[n], atol=1e-10)
                assert log10 == pytest.approx(rep.log_precision[n] / math.log(10.0), abs=1e-9)
    finally:
        session.refit(fusion="components", covariance="paper")


def test_moving_a_frame_changes_the_reference(session: Session) -> None:
    frame = session.movable_frames[0]
    before = session.execute(dt=DT)
    x, y, yaw = session.poses[frame]
    session.move_frame(frame, x=x - 0.05)
    try:
        after = session.execute(dt=DT)
    finally:
        session.move_frame(frame, x=x)
    assert np.abs(after.position[-1] - before.position[-1]).max() > 0.01


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"occlusions": {"dust_9": [(1, 2)]}}, "unknown frame 'dust_9'"),
        ({"occlusions": {"robot": [(1, 2)]}}, "fixed and always observed"),
        ({"occlusions": {"dust_1": [(6, 1)]}}, "ends before it starts"),
        ({"occlusions": {"dust_1": [(math.nan, 1)]}}, "w0 must be finite"),
        ({"occlusions": {"dust_1": [(1, 2, 3)]}}, "list of \\(w0, w1\\) pairs"),
        ({"occlusions": {"dust_1": "1,2"}}, "list of \\(w0, w1\\) pairs"),
        ({"occlusions": [("dust_1", 1, 2)]}, "must map frame names"),
        ({"dt": 0.0}, "dt must be a finite positive number"),
        ({"dt": -0.05}, "dt must be a finite positive number"),
        ({"dt": math.nan}, "dt must be a finite positive number"),
        ({"dt": math.inf}, "dt must be a finite positive number"),
        ({"dt": "0.05"}, "dt must be a positive number"),
        ({"max_duration": 0.0}, "max_duration must be a finite positive number"),
        ({"dt": 1e-6, "max_duration": 30.0}, "control steps"),
        ({"omega": -1.0}, "omega must be a finite positive number"),
        ({"tolerance": [1e-3]}, "tolerance must be 4 positive numbers"),
    ],
)
def test_bad_arguments_are_value_errors(session: Session, kwargs: dict, message: str) -> None:
    events = len(session.events)
    with pytest.raises(ValueError, match=message):
        session.execute(**kwargs)
    assert len(session.events) == events


def test_a_planar_task_inferred_from_pbdlib_data_runs_too() -> None:
    from _pbdlib import pbdlib_file

    planar = Session(dataset=pbdlib_file("Data02.mat"), time_scale=0.1, n_components=3)
    dt = planar.task.duration / 100
    # a 0.2 s movement: the LQR (r = 1e-2) lags it and settles at its end in ~0.5 s more
    free = planar.execute(dt=dt, max_duration=5 * planar.task.duration)
    assert free.completed and free.waits == []
    assert free.position.shape == (len(free.wall_time), len(planar.task.output_names))
    frame = planar.movable_frames[0]
    planar.set_observed(frame, False)
    gated = planar.confidence_gate  # the reproduction without it (the session's own grid)
    planar.set_observed(frame, True)
    assert gated.any(), f"hiding {frame} gates no step"
    run = planar.execute({frame: [(0.0, math.inf)]}, dt=dt, max_duration=2 * planar.task.duration)
    assert not run.completed and {name for name, _ in run.waits} == {frame}
    assert run.phase[-1] <= planar.t[np.argmax(gated)]  # it stops before the first gated step
