"""Robot runs of a Session: :meth:`~ExecutionMixin.execute` (a computation), and a live run fed
the Session's state one control step at a time (the browser's), recorded as ``start_robot`` /
``stop_robot`` events whose record replay rebuilds exactly.

The live run reads the frames *as they are now* at every step -- the observed flags (unticking a
frame occludes it from that moment), the windows, the poses (moving a frame changes the reference
from then on) and the threshold -- and remembers at which step each of them changed. That
schedule, with ``dt`` and ``omega``, is the run's record; :func:`rebuild` feeds it to a fresh
:class:`~workbench.session.execution.RobotStepper` and gets the same :class:`Execution`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from workbench.model.control import Tracking, lqr_stiffness, lqr_tracking
from workbench.model.field import ReferenceField
from workbench.session.execution import (
    CONTROLLERS,
    DEFAULT_CONTROL_COST,
    DEFAULT_OMEGA,
    SETTLE_FRACTION,
    Availability,
    Execution,
    RobotStepper,
    check_occlusions,
    check_push,
    positive,
    simulate,
)
from workbench.session.journal import operation
from workbench.session.memory import RememberedPose
from workbench.session.robot_checks import check_kick
from workbench.session.run_memory import RunMemory
from workbench.session.state import Part

__all__ = ["ExecutionMixin", "LiveRun", "rebuild", "waiting_status"]


def availability(
    frame_names: Sequence[str], fixed: Sequence[str], observed: Mapping[str, bool], windows: Mapping
) -> Availability:
    """``available(phase) -> (P,)`` bool of observed flags and windows (fixed frames always)."""
    always = np.array([name in fixed for name in frame_names])
    flags = np.array([bool(observed[name]) for name in frame_names]) | always
    spans = np.array([windows[name] for name in frame_names], dtype=float).reshape(len(frame_names), 2)
    return Availability(flags, always, spans)


def _json_entry(value: Any) -> Any:
    return list(value) if isinstance(value, tuple | list) else value


def _changes(old: Mapping[str, Any] | None, new: Mapping[str, Any]) -> dict[str, Any]:
    """The parts of state ``new`` (the Session's live parts, :meth:`ExecutionMixin.robot_state`)
    that differ from ``old`` (all of it when ``old`` is None), as JSON-ready values: per-frame
    entries only for the frames that changed."""
    out: dict[str, Any] = {}
    for key, value in new.items():
        if not isinstance(value, Mapping):
            if old is None or old.get(key) != value:
                out[key] = _json_entry(value)
            continue
        changed = {
            name: _json_entry(v) for name, v in value.items()
            if old is None or old.get(key, {}).get(name) != v
        }
        if changed:
            out[key] = changed
    return out


class LiveRun:
    """A robot run over a Session, advanced with :meth:`step` (one control step each call).

    Parameters
    ----------
    session : the Session (its model, settings and task are used; its state is read per step)
    dt : control step (s);  omega : the spring-damper's natural frequency (rad/s)
    state : the Session's state at the start (default: read now, :meth:`ExecutionMixin.robot_state`)
    controller : ``"lqr"`` or ``"spring_damper"``;  control_cost : the LQR's ``r``
    """

    def __init__(
        self, session: Any, dt: float = 0.05, omega: float = DEFAULT_OMEGA, state: Mapping | None = None,
        controller: str = "lqr", control_cost: float = DEFAULT_CONTROL_COST,
    ) -> None:
        self.session = session
        self.state = dict(session.robot_state() if state is None else state)
        self.schedule: list[list] = [[0, _changes(None, self.state)]]
        self._poses = dict(self.state["poses"])
        task = session.task
        remember = self.state.get("remember", {})
        self.seen_poses: dict[str, tuple[float, ...]] = {}
        """Each frame's pose at its last sighting in the run."""
        self.memory = RunMemory(
            np.array([bool(remember.get(name, False)) for name in task.frame_names]), session.memory_noise,
            session.memory_position_dims,
        )
        self._available = availability(
            task.frame_names, task.fixed_frames, self.state["observed"], self.state["windows"]
        )
        self.stepper = RobotStepper(
            session.reference_field(self._poses), self._available(task.time_range[0]),
            task.time_range, dt, self.state["threshold"], omega, session.settle_tolerance(),
            task.frame_names, np.array([f.movable for f in task.frames]), controller=controller,
            control_cost=control_cost, memory=self.memory,
        )

    @property
    def finished(self) -> bool:
        return self.stepper.finished

    def step(self, state: Mapping | None = None, end: bool = False) -> bool:
        """One control step with the Session's ``state`` now (default: read it); ``end`` stops
        the run after this sample. Returns True while the run goes on."""
        state = dict(self.session.robot_state() if state is None else state)
        changes = _changes(self.state, state)
        if changes:
            self._apply(changes)
            self.state = state
            self.schedule.append([self.stepper.steps, changes])
        going = self.stepper.step(self._available, end=end)
        wall = (self.stepper.steps - 1) * self.stepper.dt  # the sample just taken
        for j in np.flatnonzero(self.memory.last_seen == wall):  # seen there: at the poses of now
            name = self.session.task.frame_names[j]
            self.seen_poses[name] = tuple(self._poses[name])
        return going

    def remembered(self) -> dict[str, RememberedPose]:
        """The frames the last sample held at their last-seen pose in this run (not seen then),
        each with the pose it was last seen at, its position covariance and when (what a view
        draws as a ghost during the run)."""
        if not self.stepper.recalled:
            return {}
        frames, variance = self.stepper.recalled[-1]
        names, k = self.session.task.frame_names, len(self.session.task.position_dims)
        return {
            names[j]: RememberedPose(self.seen_poses[names[j]], variance[j] * np.eye(k),
                                     float(self.memory.last_seen[j]))
            for j in np.flatnonzero(frames)
        }

    def push(self, kick: Sequence[float]) -> None:
        """A velocity kick ``(D,)`` now, before the next step (a ``{"push": kick}`` entry of the
        schedule)."""
        kick = check_kick(kick, len(self.stepper.velocity))
        self.stepper.push(kick)
        self.schedule.append([self.stepper.steps, {"push": kick.tolist()}])

    def _apply(self, changes: Mapping[str, Any]) -> None:
        task = self.session.task
        observed = {**self.state["observed"], **changes.get("observed", {})}
        windows = {**self.state["windows"], **{n: tuple(w) for n, w in changes.get("windows", {}).items()}}
        self._available = availability(task.frame_names, task.fixed_frames, observed, windows)
        if "poses" in changes:
            self._poses.update({n: tuple(p) for n, p in changes["poses"].items()})
            self.stepper.gmr = self.session.reference_field(self._poses)
        if "threshold" in changes:
            self.stepper.threshold = float(changes["threshold"])
        if "remember" in changes:
            for name, flag in changes["remember"].items():
                self.memory.remembered[task.frame_names.index(name)] = bool(flag)

    def result(self) -> Execution:
        return self.stepper.result()

    def record(self) -> dict:
        """The ``stop_robot`` event's arguments: everything :func:`rebuild` needs."""
        return {
            "dt": self.stepper.dt,
            "omega": self.stepper.omega,
            "controller": self.stepper.controller,
            "control_cost": self.stepper.control_cost,
            "steps": self.stepper.steps,
            "completed": self.stepper.completed,
            "schedule": [[step, dict(changes)] for step, changes in self.schedule],
        }

    def status(self) -> str:
        """A status line: running, waiting for a frame, completed or stopped."""
        stepper = self.stepper
        if stepper.steps == 0:
            return "Robot: starting."
        if stepper.completed:
            return f"Robot: completed in {stepper.wall_time - stepper.dt:.2f} s."
        waiting = waiting_status(stepper)
        if stepper.finished:
            return f"Robot: stopped at phase {stepper.samples['phase'][-1]:.2f} s" + (
                f" ({waiting})." if waiting else "."
            )
        if waiting:
            return f"Robot: {waiting}"
        return f"Robot: running, phase {stepper.samples['phase'][-1]:.2f} s at {stepper.wall_time:.2f} s."


def waiting_status(stepper: RobotStepper) -> str | None:
    """``"waiting for dust_1: log10 precision 10.6 < gate 10.9"`` while the robot holds (None
    otherwise): the precision of the next step (Fig. 8) is below the confidence gate."""
    if not stepper.waiting:
        return None
    frames = " and ".join(stepper.awaited[-1]) or "a frame"
    confidence = stepper.last_confidence
    if not math.isfinite(confidence):
        return f"waiting for {frames}: no frame seen (gate {stepper.threshold:.1f})"
    return f"waiting for {frames}: log10 precision {confidence:.1f} < gate {stepper.threshold:.1f}"


def rebuild(session: Any, state: Mapping, record: Mapping) -> Execution:
    """The :class:`Execution` of a recorded run: ``state`` is the Session's at the run's start,
    ``record`` the ``stop_robot`` event's arguments (:meth:`LiveRun.record`)."""
    schedule = record["schedule"]
    run = LiveRun(
        session, record["dt"], record["omega"], state=_merged(session, None, schedule[0][1]),
        controller=record.get("controller", "spring_damper"),
        control_cost=record.get("control_cost", DEFAULT_CONTROL_COST),
    )
    pushes_at: dict[int, list] = {}
    changes_at: dict[int, Mapping] = {}
    for step, changes in schedule[1:]:
        if "push" in changes:
            pushes_at.setdefault(int(step), []).append(changes["push"])
        else:
            changes_at[int(step)] = changes
    for k in range(int(record["steps"])):
        for kick in pushes_at.get(k, ()):
            run.push(kick)
        current = _merged(session, run.state, changes_at[k]) if k in changes_at else run.state
        if not run.step(current, end=k == int(record["steps"]) - 1):
            break
    return run.result()


def _merged(session: Any, state: Mapping | None, changes: Mapping) -> dict:
    """``state`` with ``changes`` (JSON, loaded by each part's declaration) applied."""
    out: dict[str, Any] = {k: dict(v) if isinstance(v, dict) else v for k, v in (state or {}).items()}
    parts = session.state.parts
    for key, value in changes.items():
        loaded = parts[key].loaded(value)
        if isinstance(loaded, dict):
            out.setdefault(key, {}).update(loaded)
        else:
            out[key] = loaded
    return out


class ExecutionMixin:
    """Robot runs: :meth:`execute` (a computation) and the ``start_robot`` / ``stop_robot``
    operations that record a live run (:class:`LiveRun`) in the event log."""

    STATE = {
        "robot_start": Part("the live parts when the running robot started (None: no run)", undo=False,
                            default=None),
        "last_execution": Part("the run of the last stop_robot event, rebuilt from its record", undo=False,
                               identity=True, default=None),
    }

    @property
    def last_execution(self) -> Execution | None:
        """The run of the last ``stop_robot`` event, rebuilt from its record (replay gets it too)."""
        return self.state.last_execution

    def reference_field(self, poses: Mapping[str, Sequence[float]] | None = None) -> ReferenceField:
        """The GMR of the current model at single phases, for the frames at ``poses`` (default:
        their current poses)."""
        with self.lock:
            model, settings = self.state.model, self.state.settings
            frames = self.task_parameters(self.grid[:1], poses=poses)
        return ReferenceField(
            model, frames.A[0], frames.b[0], fusion=settings["fusion"], covariance=settings["covariance"]
        )

    def lqr_plan(self, control_cost: float = DEFAULT_CONTROL_COST) -> Tracking:
        """The LQR's tracking of the current reproduction (:func:`workbench.model.lqr_tracking`,
        its time step as the control step): its stiffness along the movement is what the
        robot's will be, softer where a frame is not seen."""
        rep = self.reproduction
        dt = float(rep.t[1] - rep.t[0]) if len(rep.t) > 1 else 1.0
        return lqr_tracking(rep, dt=dt, control_cost=control_cost)

    def lqr_stiffness(self, control_cost: float = DEFAULT_CONTROL_COST) -> np.ndarray:
        """``Kp_t (T-1, D, D)`` of :meth:`lqr_plan` (:func:`workbench.model.control.lqr_stiffness`:
        no rollout), cached until the reproduction changes."""
        def compute() -> np.ndarray:
            rep = self.reproduction
            dt = float(rep.t[1] - rep.t[0]) if len(rep.t) > 1 else 1.0
            return lqr_stiffness(rep, dt=dt, control_cost=control_cost)

        return self.outputs.get("lqr_stiffness", compute, control_cost).copy()

    def robot_state(self) -> dict[str, Any]:
        """What a robot run reads from the Session at every step (a consistent snapshot of the
        parts declared ``live``: poses, observed flags, windows, the confidence threshold and
        the remembered frames)."""
        with self.lock:
            return {k: dict(v) if isinstance(v, Mapping) else v for k, v in self.state.live().items()}

    def observed_at(self) -> Callable[[float], np.ndarray]:
        """``available(phase) -> (P,)`` bool of the current flags and windows (a snapshot)."""
        state = self.robot_state()
        return availability(self.frame_names, self.task.fixed_frames, state["observed"], state["windows"])

    def _run_memory(self) -> RunMemory | None:
        """The online memory of a run of :meth:`execute` (None when no frame is remembered)."""
        remember = np.array([bool(self.state.remember.get(n, False)) for n in self.frame_names])
        return RunMemory(remember, self.memory_noise, self.memory_position_dims) if remember.any() else None

    def settle_tolerance(self) -> np.ndarray:
        """``(D,)``: :data:`SETTLE_FRACTION` of the demonstrations' extent in each output."""
        outputs = np.concatenate([demo.data[:, 1:] for demo in self.demoset.demos])
        extent = np.ptp(outputs, axis=0)
        return SETTLE_FRACTION * np.where(extent > 0, extent, 1.0)

    def execute(
        self,
        occlusions: Mapping[str, Sequence[Sequence[float]]] | None = None,
        dt: float = 0.05,
        max_duration: float | None = None,
        omega: float = DEFAULT_OMEGA,
        tolerance: Sequence[float] | None = None,
        controller: str = "lqr",
        control_cost: float = DEFAULT_CONTROL_COST,
        push: tuple[float, Sequence[float]] | None = None,
    ) -> Execution:
        """Simulate the robot executing the current reproduction, waiting where the model is
        not confident (see :mod:`workbench.session.execution`).

        Parameters
        ----------
        occlusions : mapping frame -> list of (w0, w1)
            Wall-clock intervals (s from the start of the run, closed; ``w1`` may be ``inf``) in
            which the frame is not seen, on top of the flags and windows (a remembered frame is
            held as last seen in the run, :mod:`~workbench.session.run_memory`).
        dt : control step (s)
        max_duration : wall time at which an unfinished run stops (default 3x the task's duration)
        omega : natural frequency of the tracking spring-damper (rad/s); also the settling
            velocity's scale (``omega * tolerance``)
        tolerance : (D,) settling tolerance per output (default :meth:`settle_tolerance`)
        controller : ``"lqr"`` (the finite-horizon LQR whose state cost is the GMR precision,
            :func:`workbench.model.lqr_tracking`) or ``"spring_damper"``
        control_cost : the LQR's ``r`` (its cost ``r |u|^2`` per step)
        push : ``(wall_time, velocity_kick (D,))``, a kick added to the robot's velocity at that
            control step ("push the robot")

        Returns
        -------
        Execution. A computation: no state changes and no event is emitted.
        """
        dt = positive(dt, "dt")
        longest = 3.0 * self.task.duration
        duration = longest if max_duration is None else positive(max_duration, "max_duration")
        checked = check_occlusions(occlusions, self.frame_names, self.movable_frames)
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        control_cost = positive(control_cost, "control_cost")
        kick = check_push(push, len(self.task.output_names))
        if tolerance is None:
            tol = self.settle_tolerance()
        else:
            tol = np.asarray(tolerance, dtype=float)
            n_outputs = len(self.task.output_names)
            if tol.shape != (n_outputs,) or not np.all(np.isfinite(tol) & (tol > 0)):
                raise ValueError(f"tolerance must be {n_outputs} positive numbers, got {tolerance!r}")
        with self.lock:
            gmr, observed, threshold, memory = (
                self.reference_field(), self.observed_at(), self.state.threshold, self._run_memory())
        return simulate(
            gmr, observed, checked, frame_names=self.frame_names,
            movable=np.array([n in self.movable_frames for n in self.frame_names]),
            time_range=self.task.time_range, dt=dt, max_duration=duration,
            threshold=threshold, omega=omega, tolerance=tol, controller=controller,
            control_cost=control_cost, push=kick, memory=memory,
        )

    @operation(text=lambda a: f"robot run started ({a.get('controller', 'spring_damper').replace('_', '-')})")
    def start_robot(
        self, dt: float = 0.05, omega: float = DEFAULT_OMEGA, controller: str = "lqr",
        control_cost: float = DEFAULT_CONTROL_COST,
    ) -> None:
        """Record the start of a live robot run (the state now is its start; no state changes)."""
        dt, omega = positive(dt, "dt"), positive(omega, "omega")
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        control_cost = positive(control_cost, "control_cost")
        with self.lock:
            self.state.set(robot_start=self.robot_state())
            self.emit(
                "start_robot",
                {"dt": dt, "omega": omega, "controller": controller, "control_cost": control_cost},
            )

    @operation(text=lambda a: (
        f"robot run {'completed' if a.get('completed') else 'stopped'} after {a.get('steps', '?')} "
        "control steps"))
    def stop_robot(
        self, dt: float, omega: float, steps: int, completed: bool, schedule: Sequence,
        controller: str = "spring_damper", control_cost: float = DEFAULT_CONTROL_COST,
    ) -> None:
        """Record the end of the live run started by the last ``start_robot``: its control
        ``steps``, whether it ``completed``, the ``schedule`` of the state it read and of its
        pushes, and its ``controller`` (a record without one, from before the LQR, is the
        spring-damper's) (:meth:`LiveRun.record`). The run is rebuilt from them into
        :attr:`last_execution`; a record that does not rebuild is refused."""
        with self.lock:
            start = self.state.robot_start
            if start is None:
                raise ValueError("stop_robot without a start_robot: no robot run is going on")
            record = _check_record(dt, omega, steps, completed, schedule)
            if controller not in CONTROLLERS:
                raise ValueError(f"stop_robot: controller must be one of {CONTROLLERS}, got {controller!r}")
            record.update(controller=controller, control_cost=positive(control_cost, "control_cost"))
            run = rebuild(self, start, record)
            if len(run.wall_time) != record["steps"] or run.completed != record["completed"]:
                raise ValueError(
                    f"the robot run record does not rebuild: {len(run.wall_time)} steps "
                    f"(completed {run.completed}) instead of {record['steps']} ({record['completed']})"
                )
            self.state.set(robot_start=None, last_execution=run)
            self.emit("stop_robot", record)


def _check_record(dt: Any, omega: Any, steps: Any, completed: Any, schedule: Any) -> dict:
    """A validated ``stop_robot`` record (JSON-ready), or ``ValueError``."""
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise ValueError(f"stop_robot: steps must be a positive integer, got {steps!r}")
    if not isinstance(completed, bool | np.bool_):
        raise ValueError(f"stop_robot: completed must be True or False, got {completed!r}")
    ok = isinstance(schedule, Sequence) and len(schedule) >= 1 and all(
        isinstance(item, Sequence) and len(item) == 2 and isinstance(item[0], int)
        and isinstance(item[1], Mapping) for item in schedule
    )
    if not ok or schedule[0][0] != 0:
        raise ValueError(
            "stop_robot: schedule must be a list of [step, changes] starting at step 0, "
            f"got {schedule!r}"
        )
    return {
        "dt": positive(dt, "dt"), "omega": positive(omega, "omega"), "steps": int(steps),
        "completed": bool(completed), "schedule": [[int(k), dict(c)] for k, c in schedule],
    }
