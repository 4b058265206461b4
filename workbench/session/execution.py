"""Running the robot: a simulated execution that waits while the model is not confident.

The paper's closing idea, made concrete. A simulated robot follows the GMR reference in *wall
time*; the reference is recomputed at every control step with the frames seen *now*, and when the
confidence gate (``log10 |Sigma_hat^-1|`` below the threshold) is closed at the next phase step the
phase stops and the robot holds until a frame is seen again and the gate opens.

One control step (``dt`` of wall time) at wall time ``w_k``, phase ``s_k``:

1. the availability is what is seen now: the frame's observed flag and window at the phase, minus
   the occlusions active at ``w_k``;
2. the GMR at the next phase ``s' = min(s_k + dt, t_end)`` under that availability gives the
   reference ``r`` and the confidence ``c``; if ``c`` is below the threshold the robot *waits*:
   the phase stays, else ``s_{k+1} = s'``;
3. the controller moves the robot over the step (:mod:`workbench.session.tracking`):

   - ``"lqr"`` (the default): the finite-horizon LQR whose state cost is the GMR precision
     (:func:`workbench.model.lqr_tracking`), planned over the remaining phases under what is seen
     now, from the actual state, on the discrete double integrator; stiff where the
     demonstrations agree, compliant where they vary or a frame is missing. While it waits it
     holds its position, and at the end the reproduction's end, with the current step's
     stationary gains;
   - ``"spring_damper"``: a critically damped spring-damper of natural frequency ``omega``
     (unit mass, ``x'' = omega^2 (r - x) - 2 omega x'``) pulling to the command ``r`` (kept while
     waiting), integrated exactly over the step, so any ``dt`` is stable and nothing overshoots.
     Following a reference ``R`` the error at a sample is
     ``x(w_n) - R(s_n) = -sum_k Delta_k g(w_n - w_k)`` with ``Delta_k`` the command's jumps and
     ``g(tau) = (1 + omega tau) exp(-omega tau)`` its step response: a reference moving at speed
     ``u`` is followed ``2 u / omega`` behind.

A *push* adds a velocity kick at a control step (the LQR returns along the demonstrated
variability, the spring-damper straight). The run ends when the phase is at the end, the gate
there is open and the robot has settled (``completed``), or at ``max_duration``.

:class:`RobotStepper` advances one control step at a time with the current availability (the
browser drives it live); :func:`simulate` loops it over wall-clock occlusion intervals (what
:meth:`Session.execute` runs). The reference itself is :class:`workbench.model.field.ReferenceField`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.model.control import CONTROLLERS, DEFAULT_CONTROL_COST, DEFAULT_OMEGA
from workbench.model.field import ReferenceField
from workbench.session.robot_checks import check_kick, check_occlusions, check_push, positive
from workbench.session.run_memory import RunMemory, recall_step
from workbench.session.tracking import LQRTracker, SpringDamperTracker

__all__ = [
    "CONTROLLERS",
    "DEFAULT_CONTROL_COST",
    "DEFAULT_OMEGA",
    "MAX_CONTROL_STEPS",
    "Availability",
    "Execution",
    "RobotStepper",
    "check_occlusions",
    "check_push",
    "positive",
    "simulate",
]

MAX_CONTROL_STEPS = 1_000_000
"""Most control steps one execution may take (``max_duration / dt``)."""
SETTLE_FRACTION = 1e-3
"""Default settling tolerance per output: this fraction of the demonstrations' extent."""


@dataclass(frozen=True)
class Execution:
    """A simulated execution, one sample per control step.

    Attributes
    ----------
    wall_time : (W,) array, ``k dt`` from the start of the run (s)
    phase : (W,) array, the model's time input at each sample
    position : (W, D) array, the robot's outputs (the task's units)
    velocity : (W, D) array
    reference : (W, D) array, the point the robot tracks from this sample on (the reference at
        the next phase; while waiting the spring-damper's last command, or the LQR's hold point)
    confidence : (W,) array, ``log10 |Sigma_hat^-1|`` at the next phase under the availability
        at this sample (``-inf`` when no frame is seen)
    waiting : (W,) bool array, the robot holds from this sample on (gate closed)
    completed : bool, the phase reached the end and the robot settled
    waits : list of ``(frame, (w0, w1))``, the wall-time intervals the robot waited and the frame
        whose return it waited for (one entry per frame when several were missing)
    threshold : float, the confidence threshold (log10)
    dt, omega : float, the control step (s) and the spring-damper's natural frequency (rad/s)
    controller : ``"lqr"`` or ``"spring_damper"``;  control_cost : the LQR's ``r``
    stiffness, damping : (W, D, D) arrays, the gains ``Kp``, ``Kv`` applied from this sample on
        (the spring-damper's are ``omega^2 I`` and ``2 omega I``)
    pushes : list of ``(wall_time, kick)``, the velocity kicks applied (at those samples)
    remembered : (W, P) bool, the remembered frames used at their last-seen pose at each sample
        (not seen then, seen earlier in the run; :mod:`workbench.session.run_memory`)
    remembered_variance : (W, P) array, the per-axis variance of those frames' origins (0 elsewhere)
    """

    wall_time: np.ndarray
    phase: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    reference: np.ndarray
    confidence: np.ndarray
    waiting: np.ndarray
    completed: bool
    waits: list[tuple[str, tuple[float, float]]]
    threshold: float
    dt: float
    omega: float
    controller: str = "spring_damper"
    control_cost: float = DEFAULT_CONTROL_COST
    stiffness: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))
    damping: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))
    pushes: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)
    remembered: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    remembered_variance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def duration(self) -> float:
        """Wall-clock length of the run (s)."""
        return float(self.wall_time[-1])

    @property
    def log_det_stiffness(self) -> np.ndarray:
        """``log10 |Kp|`` per sample ``(W,)`` (``-inf`` where ``Kp`` is singular)."""
        sign, logdet = np.linalg.slogdet(self.stiffness)
        return np.where(sign > 0, logdet / math.log(10.0), -np.inf)

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-sample arrays by name (what an ``.npz`` holds)."""
        names = (
            "wall_time", "phase", "position", "velocity", "reference", "confidence", "waiting",
            "stiffness", "damping",
        )
        return {name: getattr(self, name) for name in names}


@dataclass(frozen=True)
class Availability:
    """The frames seen now, at any phase: ``seen & (fixed | lo <= phase <= hi)``.

    Attributes
    ----------
    seen : (P,) bool, seen now (observed, not occluded; fixed frames always);  fixed : (P,) bool
    windows : (P, 2) the phase window of each frame
    """

    seen: np.ndarray
    fixed: np.ndarray
    windows: np.ndarray

    def __call__(self, phase: float) -> np.ndarray:
        """``(P,)`` bool at one phase."""
        inside = (self.windows[:, 0] <= phase) & (phase <= self.windows[:, 1])
        return self.seen & (self.fixed | inside)

    def over(self, phases: np.ndarray) -> np.ndarray:
        """``(n, P)`` bool at each of ``phases (n,)``."""
        p = np.asarray(phases, dtype=float)[:, None]
        return self.seen & (self.fixed | ((self.windows[:, 0] <= p) & (p <= self.windows[:, 1])))

    def without(self, hidden: np.ndarray) -> Availability:
        """The same with the ``hidden (P,)`` movable frames not seen."""
        hidden = np.asarray(hidden, dtype=bool) & ~self.fixed
        return Availability(self.seen & ~hidden, self.fixed, self.windows)

    @property
    def key(self) -> bytes:
        """Equal keys, equal availability at every phase."""
        return self.seen.tobytes() + self.fixed.tobytes() + self.windows.tobytes()


def phase_grid(time_range: tuple[float, float], dt: float) -> np.ndarray:
    """``min(t_start + k dt, t_end)`` for ``k = 0 ..`` the first that reaches ``t_end``."""
    t_start, t_end = time_range
    n = max(int(math.ceil((t_end - t_start) / dt - 1e-9)), 0)
    while t_start + n * dt < t_end:
        n += 1
    while n > 0 and t_start + (n - 1) * dt >= t_end:
        n -= 1
    return np.minimum(t_start + dt * np.arange(n + 1), t_end)


def make_tracker(controller: str, omega: float, control_cost: float, dt: float, phases, n_outputs: int):
    """The run's controller state (:mod:`workbench.session.tracking`), or ``ValueError``."""
    if controller == "lqr":
        return LQRTracker(positive(control_cost, "control_cost"), dt, phases)
    if controller == "spring_damper":
        return SpringDamperTracker(omega, n_outputs)
    raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")


class RobotStepper:
    """A robot run advanced one control step at a time (shared by :func:`simulate` and the
    browser's live run).

    Parameters
    ----------
    gmr : the reference to follow; assign ``stepper.gmr`` anew when the frames move
    start_available : (P,) bool, the frames seen at the start (the robot starts at rest at the
        reference of the first phase under them)
    time_range : (t_start, t_end) of the phase
    dt : control step (s);  threshold : confidence threshold (log10 precision)
    omega : the spring-damper's natural frequency (rad/s; also sets the settling velocity)
    tolerance : (D,) settling tolerance per output (and ``omega`` times it for the velocity)
    frame_names : (P,) names;  movable : (P,) bool, the frames that can go missing
    controller : ``"lqr"`` (default) or ``"spring_damper"``;  control_cost : the LQR's ``r``
    memory : a :class:`~workbench.session.run_memory.RunMemory` (remembered frames), or None

    ``gmr`` is the field of the frames' current poses; :attr:`active` the one a step used (with
    the remembered frames at their last-seen poses, or ``gmr`` itself when none is recalled).
    """

    SAMPLES = (
        "wall_time", "phase", "position", "velocity", "reference", "confidence", "waiting",
        "stiffness", "damping",
    )

    def __init__(
        self,
        gmr: ReferenceField,
        start_available: np.ndarray,
        time_range: tuple[float, float],
        dt: float,
        threshold: float,
        omega: float,
        tolerance: np.ndarray,
        frame_names: Sequence[str],
        movable: np.ndarray,
        controller: str = "lqr",
        control_cost: float = DEFAULT_CONTROL_COST,
        memory: RunMemory | None = None,
    ) -> None:
        self.gmr = self.active = gmr
        self.memory = memory
        self.recalled: list[tuple[np.ndarray, np.ndarray]] = []
        self.time_range = (float(time_range[0]), float(time_range[1]))
        self.dt, self.omega = positive(dt, "dt"), positive(omega, "omega")
        self.threshold = float(threshold)
        self.tolerance = np.asarray(tolerance, dtype=float)
        self.frame_names, self.movable = tuple(frame_names), np.asarray(movable, dtype=bool)
        self.phases = phase_grid(self.time_range, self.dt)
        start, _ = gmr.evaluate(self.time_range[0], np.asarray(start_available, dtype=bool))
        if not np.all(np.isfinite(start)):
            raise ValueError("no frame is seen at the start of the run; observe a frame first")
        self.tracker = make_tracker(controller, self.omega, control_cost, self.dt, self.phases, len(start))
        self.controller = self.tracker.name
        self.control_cost = float(control_cost)
        self._advanced = 0  # phase steps taken: phase = t_start + advanced * dt (capped)
        self.position, self.velocity = start.copy(), np.zeros_like(start)
        self.command = start.copy()
        self.samples: dict[str, list] = {name: [] for name in self.SAMPLES}
        self.awaited: list[tuple[str, ...]] = []
        self.pushes: list[tuple[int, np.ndarray]] = []
        self.finished = self.completed = False
        self._last_key: tuple | None = None
        self._last_answer: tuple = ()

    @property
    def steps(self) -> int:
        """Control steps taken so far."""
        return len(self.samples["waiting"])

    @property
    def wall_time(self) -> float:
        return self.steps * self.dt

    @property
    def phase_index(self) -> int:
        """The index of the current phase in :attr:`phases`."""
        return min(self._advanced, len(self.phases) - 1)

    @property
    def phase(self) -> float:
        return float(self.phases[self.phase_index])

    @property
    def waiting(self) -> bool:
        """Whether the robot held at the last sample."""
        return bool(self.samples["waiting"] and self.samples["waiting"][-1])

    @property
    def last_confidence(self) -> float:
        return self.samples["confidence"][-1] if self.samples["confidence"] else math.nan

    def push(self, kick: Sequence[float]) -> None:
        """Add the velocity ``kick (D,)`` now (it shows in the next sample)."""
        if self.finished:
            raise ValueError("the run has finished; start a new one")
        kick = check_kick(kick, len(self.velocity))
        self.velocity = self.velocity + kick
        self.pushes.append((self.steps, kick))

    def step(self, available_at: Callable[[float], np.ndarray], end: bool = False) -> bool:
        """Decide at the current sample with the frames seen now (``available_at(phase) -> (P,)``
        bool), record it and, unless the run finished here or ``end`` is set, move one ``dt``.

        Returns True while the run goes on (False once it completed or ``end`` was given).
        """
        if self.finished:
            raise ValueError("the run has finished; start a new one")
        t_end = self.time_range[1]
        phase = self.phase
        next_phase = float(self.phases[min(self.phase_index + 1, len(self.phases) - 1)])
        available = np.asarray(available_at(next_phase), dtype=bool)
        available_at, available, recall_key = recall_step(self, available_at, available)
        # while waiting, every step asks the same question (unless the frames, the availability
        # or the threshold changed: a threshold lowered during a wait must release the robot)
        key = (id(self.active), recall_key, next_phase, available.tobytes(), self.threshold)
        if key != self._last_key:
            reference, confidence = self.active.evaluate(next_phase, available)
            waiting = not confidence >= self.threshold
            awaited = self._awaited(next_phase, available) if waiting else ()
            self._last_key, self._last_answer = key, (reference, confidence, waiting, awaited)
        reference, confidence, waiting, awaited = self._last_answer
        control = self.tracker.control(self, available_at, reference, waiting)
        self.command = control.command
        at_end = phase >= t_end
        settled = bool(
            np.all(np.abs(self.position - self.command) <= self.tolerance)
            and np.all(np.abs(self.velocity) <= self.tolerance * self.omega)
        )
        self._record(phase, confidence, waiting, awaited, control)
        if at_end and not waiting and settled:
            self.finished = self.completed = True
            return False
        if end:
            self.finished = True
            return False
        if not waiting:
            self._advanced += 1
        self.position, self.velocity = self.tracker.move(self.position, self.velocity, control, self.dt)
        return True

    def abort(self) -> None:
        """End the run here, without a further sample (e.g. the model it follows is gone)."""
        self.finished = True

    def _record(
        self, phase: float, confidence: float, waiting: bool, awaited: tuple[str, ...], control: Any
    ) -> None:
        values = dict(
            wall_time=self.wall_time, phase=phase, position=self.position.copy(),
            velocity=self.velocity.copy(), reference=self.command.copy(), confidence=confidence,
            waiting=waiting, stiffness=control.stiffness, damping=control.damping,
        )
        for name, value in values.items():
            self.samples[name].append(value)
        self.awaited.append(awaited)

    def _awaited(self, phase: float, available: np.ndarray) -> tuple[str, ...]:
        """The missing frames whose return alone would open the gate (all missing ones if none
        would alone)."""
        missing = [j for j in np.flatnonzero(~available) if self.movable[j]]
        opening = []
        for j in missing:
            trial = available.copy()
            trial[j] = True
            if self.active.evaluate(phase, trial)[1] >= self.threshold:
                opening.append(j)
        return tuple(self.frame_names[j] for j in (opening or missing))

    def result(self) -> Execution:
        """The samples so far as an :class:`Execution`."""
        s = self.samples
        waiting = np.array(s["waiting"], dtype=bool)
        wall = np.array(s["wall_time"], dtype=float)
        n, d = len(wall), len(self.position)
        return Execution(
            wall_time=wall,
            phase=np.array(s["phase"], dtype=float),
            position=np.array(s["position"], dtype=float).reshape(n, d),
            velocity=np.array(s["velocity"], dtype=float).reshape(n, d),
            reference=np.array(s["reference"], dtype=float).reshape(n, d),
            confidence=np.array(s["confidence"], dtype=float),
            waiting=waiting,
            completed=self.completed,
            waits=wait_intervals(wall, waiting, self.awaited, self.frame_names),
            threshold=float(self.threshold),
            dt=self.dt,
            omega=self.omega,
            controller=self.controller,
            control_cost=self.control_cost,
            stiffness=np.array(s["stiffness"], dtype=float).reshape(n, d, d),
            damping=np.array(s["damping"], dtype=float).reshape(n, d, d),
            pushes=[(step * self.dt, tuple(float(x) for x in kick)) for step, kick in self.pushes],
            remembered=np.array([f for f, _ in self.recalled], dtype=bool).reshape(n, -1),
            remembered_variance=np.array([v for _, v in self.recalled], dtype=float).reshape(n, -1),
        )


def wait_intervals(
    wall: np.ndarray, waiting: np.ndarray, awaited: Sequence[tuple[str, ...]], frame_names: Sequence[str]
) -> list[tuple[str, tuple[float, float]]]:
    """``[(frame, (w0, w1)), ...]`` sorted by start: each maximal run of samples waiting for
    ``frame``, from its first sample to the sample it resumed at (or the last sample)."""
    intervals = []
    for name in frame_names:
        inside = np.array([bool(w and name in a) for w, a in zip(waiting, awaited, strict=True)])
        edges = np.flatnonzero(np.diff(np.concatenate([[False], inside, [False]]).astype(int)))
        for first, after in zip(edges[::2], edges[1::2], strict=True):
            end = wall[after] if after < len(wall) else wall[-1]
            intervals.append((name, (float(wall[first]), float(end))))
    return sorted(intervals, key=lambda item: (item[1][0], item[0]))


def simulate(
    gmr: ReferenceField,
    observed_at: Callable[[float], np.ndarray],
    occlusions: Mapping[str, np.ndarray],
    *,
    frame_names: Sequence[str],
    movable: np.ndarray,
    time_range: tuple[float, float],
    dt: float,
    max_duration: float,
    threshold: float,
    omega: float,
    tolerance: np.ndarray,
    controller: str = "lqr",
    control_cost: float = DEFAULT_CONTROL_COST,
    push: tuple[float, np.ndarray] | None = None,
    memory: RunMemory | None = None,
) -> Execution:
    """Run a :class:`RobotStepper` until it completes or ``max_duration`` (s) of wall time.

    ``observed_at(phase) -> (P,)`` bool is the session's availability (flags and windows; an
    :class:`Availability` lets the LQR check its plan without evaluating every phase);
    ``occlusions`` (from :func:`check_occlusions`) removes frames in wall-time intervals;
    ``push`` (from :func:`check_push`) is a velocity kick at a wall time; ``memory`` the
    remembered frames (:class:`~workbench.session.run_memory.RunMemory`, None: none).
    """
    dt = positive(dt, "dt")
    max_duration = positive(max_duration, "max_duration")
    last_step = round(max_duration / dt)
    if last_step > MAX_CONTROL_STEPS:
        raise ValueError(
            f"max_duration / dt = {max_duration:g} / {dt:g} is more than {MAX_CONTROL_STEPS} control "
            "steps; raise dt or lower max_duration"
        )
    columns = [(list(frame_names).index(name), spans) for name, spans in occlusions.items() if len(spans)]
    seen_at = _occluded(observed_at, columns, len(frame_names))
    stepper = RobotStepper(
        gmr, seen_at(0.0)(time_range[0]), time_range, dt, threshold, omega, tolerance,
        tuple(frame_names), np.asarray(movable, dtype=bool), controller=controller,
        control_cost=control_cost, memory=memory,
    )
    push_step = None if push is None else round(push[0] / dt)
    while True:
        if stepper.steps == push_step:
            stepper.push(push[1])
        if not stepper.step(seen_at(stepper.wall_time), end=stepper.steps >= last_step):
            break
    return stepper.result()


def _occluded(observed_at: Callable, columns: list, n_frames: int) -> Callable[[float], Callable]:
    """``seen_at(wall) -> available(phase)``: ``observed_at`` minus the frames occluded at
    ``wall`` (an :class:`Availability` stays one, the same object while nothing changes)."""
    cache: dict[bytes, Any] = {}

    def seen_at(wall: float) -> Callable[[float], np.ndarray]:
        hidden = np.zeros(n_frames, dtype=bool)
        for j, spans in columns:
            hidden[j] = bool(np.any((spans[:, 0] <= wall) & (wall <= spans[:, 1])))
        if isinstance(observed_at, Availability):
            key = hidden.tobytes()
            if key not in cache:
                cache[key] = observed_at.without(hidden)
            return cache[key]

        def available(phase: float) -> np.ndarray:
            return np.array(observed_at(phase), dtype=bool) & ~hidden

        return available

    return seen_at
