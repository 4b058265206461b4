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
   the phase stays and the commanded reference stays the last one, else ``s_{k+1} = s'`` and the
   command becomes ``r``;
3. the robot tracks the command with a critically damped spring-damper of natural frequency
   ``omega`` (unit mass, ``x'' = omega^2 (r - x) - 2 omega x'``), integrated exactly over the step
   (the command is held constant over it), so any ``dt`` is stable and nothing overshoots.

The run ends when the phase is at the end, the gate there is open and the robot has settled
(``completed``), or at ``max_duration``. Following a reference ``R`` the error at a sample is
``x(w_n) - R(s_n) = -sum_k Delta_k g(w_n - w_k)`` with ``Delta_k`` the command's jumps and
``g(tau) = (1 + omega tau) exp(-omega tau)`` the spring-damper's step response (positive,
decreasing, integral ``2 / omega``): a reference moving at speed ``u`` is followed ``2 u / omega``
behind.

:class:`ReferenceField` evaluates the GMR at single phases for fixed frame poses, caching what
depends only on the availability pattern (the products of the frames' Gaussians); the per-step
cost is a K-component conditioning and one ``D x D`` Cholesky. :class:`RobotStepper` advances one
control step at a time with the current availability (the browser drives it live);
:func:`simulate` loops it over wall-clock occlusion intervals (what :meth:`Session.execute` runs).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.model.conditioning import Conditioner, Split, gmr_logdet, mix
from workbench.model.data import TaskParameters
from workbench.model.gaussian import log_normalize, spd_solve_identity
from workbench.model.products import FrameGroups, component_products
from workbench.model.reproduction import COVARIANCES, FUSIONS

__all__ = [
    "DEFAULT_OMEGA",
    "MAX_CONTROL_STEPS",
    "Execution",
    "ReferenceField",
    "RobotStepper",
    "check_occlusions",
    "positive",
    "simulate",
    "step_response",
]

DEFAULT_OMEGA = 30.0
"""Natural frequency of the tracking spring-damper (rad/s): settles in ~0.2 s, follows a
reference moving at ``u`` about ``2 u / omega`` behind (1 cm at 0.15 m/s)."""
MAX_CONTROL_STEPS = 1_000_000
"""Most control steps one execution may take (``max_duration / dt``)."""
SETTLE_FRACTION = 1e-3
"""Default settling tolerance per output: this fraction of the demonstrations' extent."""
LN10 = math.log(10.0)


def step_response(tau: np.ndarray, omega: float) -> np.ndarray:
    """``g(tau) = (1 + omega tau) exp(-omega tau)``: the tracking error left ``tau`` after a unit
    jump of the command (critically damped, from rest), ``(...)`` like ``tau``."""
    tau = np.asarray(tau, dtype=float)
    return (1.0 + omega * tau) * np.exp(-omega * tau)


@dataclass(frozen=True)
class Execution:
    """A simulated execution, one sample per control step.

    Attributes
    ----------
    wall_time : (W,) array, ``k dt`` from the start of the run (s)
    phase : (W,) array, the model's time input at each sample
    position : (W, D) array, the robot's outputs (the task's units)
    velocity : (W, D) array
    reference : (W, D) array, the command the robot tracks from this sample on
    confidence : (W,) array, ``log10 |Sigma_hat^-1|`` at the next phase under the availability
        at this sample (``-inf`` when no frame is seen)
    waiting : (W,) bool array, the robot holds from this sample on (gate closed)
    completed : bool, the phase reached the end and the robot settled
    waits : list of ``(frame, (w0, w1))``, the wall-time intervals the robot waited and the frame
        whose return it waited for (one entry per frame when several were missing)
    threshold : float, the confidence threshold (log10)
    dt, omega : float, the control step (s) and the spring-damper's natural frequency (rad/s)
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

    @property
    def duration(self) -> float:
        """Wall-clock length of the run (s)."""
        return float(self.wall_time[-1])

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-sample arrays by name (what an ``.npz`` holds)."""
        names = ("wall_time", "phase", "position", "velocity", "reference", "confidence", "waiting")
        return {name: getattr(self, name) for name in names}


class ReferenceField:
    """The GMR of a fitted model for fixed frame poses, at single phases and any availability.

    Parameters
    ----------
    model : a fitted :class:`~workbench.model.TPGMM`
    A : (P, d, d);  b : (P, d)  the frames at their current poses
    fusion, covariance : as :meth:`TPGMM.reproduce`

    ``fusion="components"`` (the paper's): the products of the available frames' Gaussians
    (eqs 1-2) depend only on the availability pattern, so they are computed once per pattern and
    cached; a step is then the GMR of K components at one phase (eqs 5-7), with the building
    blocks of :func:`workbench.model.reproduction.reproduce` and its fall of the precision beyond
    the training range. ``fusion="frames"`` evaluates the model's own ``reproduce`` at the phase
    (each frame's GMR depends on the phase: nothing is worth caching).
    """

    def __init__(
        self, model: Any, A: np.ndarray, b: np.ndarray, fusion: str = "components", covariance: str = "paper"
    ) -> None:
        if fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
        if covariance not in COVARIANCES:
            raise ValueError(f"covariance must be one of {COVARIANCES}, got {covariance!r}")
        self._model = model
        self._log_prior = np.log(np.maximum(np.asarray(model.priors_, dtype=float), np.finfo(float).tiny))
        self._A, self._b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
        self._fusion, self._covariance = fusion, covariance
        self._split = Split.of((0,), self._A.shape[-1])
        self._range = None
        if hasattr(model, "data_min_"):
            self._range = (float(model.data_min_[0]), float(model.data_max_[0]))
        self._patterns: dict[bytes, Conditioner] = {}
        self.n_outputs = self._A.shape[-1] - 1

    def evaluate(self, t: float, available: np.ndarray) -> tuple[np.ndarray, float]:
        """The reference ``(D,)`` and ``log10 |Sigma_hat^-1|`` at phase ``t`` with the frames
        ``available (P,)`` bool; ``(nan..., -inf)`` when no frame is available."""
        available = np.asarray(available, dtype=bool)
        if not available.any():
            return np.full(self.n_outputs, np.nan), -math.inf
        if self._fusion == "frames":
            task = TaskParameters(self._A, self._b, available, n_steps=1)
            rep = self._model.reproduce(
                np.array([float(t)]), task, fusion="frames", covariance=self._covariance
            )
            return rep.mean[0], float(rep.log_precision[0]) / LN10
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            mean, log_precision = self._components_gmr(float(t), available)
        if not (np.all(np.isfinite(mean)) and math.isfinite(log_precision)):
            raise ValueError(
                "the reference is not finite: the frames are too far outside the range of the "
                "training data; move them closer to where they were demonstrated"
            )
        return mean, log_precision / LN10

    def _products(self, available: np.ndarray) -> Conditioner:
        """Per component, the product of the available frames' Gaussians (eqs 1-2), prepared for
        conditioning on time (cached per availability pattern)."""
        key = available.tobytes()
        cached = self._patterns.get(key)
        if cached is None:
            groups = FrameGroups.from_frames(self._A[None], self._b[None], available[None])
            mean, precision, _ = component_products(groups, self._model.means_, self._model.covariances_)
            cov = spd_solve_identity(precision[0])
            cached = Conditioner.of(mean[0], cov, self._split, "component covariance (eq 2)")
            self._patterns[key] = cached
        return cached

    def _components_gmr(self, t: float, available: np.ndarray) -> tuple[np.ndarray, float]:
        """Eqs 5-7 at one ``t``: the mean ``(D,)`` and ``log |Sigma_hat^-1|``."""
        products = self._products(available)
        x = np.array([t])
        phi, log_norm = log_normalize(self._log_prior + products.log_marginal(x))
        mean, cov = mix(phi, products.mean(x), products.cond_cov, self._covariance)
        log_precision = -float(gmr_logdet(cov[None])[0])
        if self._range is not None and not self._range[0] <= t <= self._range[1]:
            # beyond the training inputs the precision falls with their density, as in reproduce
            inside = np.array([min(max(t, self._range[0]), self._range[1])])
            _, log_norm_inside = log_normalize(self._log_prior + products.log_marginal(inside))
            log_precision += self.n_outputs * min(float(log_norm - log_norm_inside), 0.0)
        return mean, log_precision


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
    omega : natural frequency (rad/s);  tolerance : (D,) settling tolerance per output
    frame_names : (P,) names;  movable : (P,) bool, the frames that can go missing
    """

    SAMPLES = ("wall_time", "phase", "position", "velocity", "reference", "confidence", "waiting")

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
    ) -> None:
        self.gmr = gmr
        self.time_range = (float(time_range[0]), float(time_range[1]))
        self.dt, self.omega = positive(dt, "dt"), positive(omega, "omega")
        self.threshold = float(threshold)
        self.tolerance = np.asarray(tolerance, dtype=float)
        self.frame_names, self.movable = tuple(frame_names), np.asarray(movable, dtype=bool)
        start, _ = gmr.evaluate(self.time_range[0], np.asarray(start_available, dtype=bool))
        if not np.all(np.isfinite(start)):
            raise ValueError("no frame is seen at the start of the run; observe a frame first")
        self._advanced = 0  # phase steps taken: phase = t_start + advanced * dt (capped)
        self.position, self.velocity = start.copy(), np.zeros_like(start)
        self.command = start.copy()
        self.samples: dict[str, list] = {name: [] for name in self.SAMPLES}
        self.awaited: list[tuple[str, ...]] = []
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
    def phase(self) -> float:
        t_start, t_end = self.time_range
        return min(t_start + self._advanced * self.dt, t_end)

    @property
    def waiting(self) -> bool:
        """Whether the robot held at the last sample."""
        return bool(self.samples["waiting"] and self.samples["waiting"][-1])

    @property
    def last_confidence(self) -> float:
        return self.samples["confidence"][-1] if self.samples["confidence"] else math.nan

    def step(self, available_at: Callable[[float], np.ndarray], end: bool = False) -> bool:
        """Decide at the current sample with the frames seen now (``available_at(phase) -> (P,)``
        bool), record it and, unless the run finished here or ``end`` is set, move one ``dt``.

        Returns True while the run goes on (False once it completed or ``end`` was given).
        """
        if self.finished:
            raise ValueError("the run has finished; start a new one")
        t_end = self.time_range[1]
        phase = self.phase
        next_phase = min(phase + self.dt, t_end)
        available = np.asarray(available_at(next_phase), dtype=bool)
        # while waiting, every step asks the same question (unless the frames, the availability
        # or the threshold changed: a threshold lowered during a wait must release the robot)
        key = (id(self.gmr), next_phase, available.tobytes(), self.threshold)
        if key != self._last_key:
            reference, confidence = self.gmr.evaluate(next_phase, available)
            waiting = not confidence >= self.threshold
            awaited = self._awaited(next_phase, available) if waiting else ()
            self._last_key, self._last_answer = key, (reference, confidence, waiting, awaited)
        reference, confidence, waiting, awaited = self._last_answer
        if not waiting:
            self.command = reference
        at_end = phase >= t_end
        settled = bool(
            np.all(np.abs(self.position - self.command) <= self.tolerance)
            and np.all(np.abs(self.velocity) <= self.tolerance * self.omega)
        )
        self._record(phase, confidence, waiting, awaited)
        if at_end and not waiting and settled:
            self.finished = self.completed = True
            return False
        if end:
            self.finished = True
            return False
        if not waiting:
            self._advanced += 1
        self._track()
        return True

    def abort(self) -> None:
        """End the run here, without a further sample (e.g. the model it follows is gone)."""
        self.finished = True

    def _record(self, phase: float, confidence: float, waiting: bool, awaited: tuple[str, ...]) -> None:
        values = dict(
            wall_time=self.wall_time, phase=phase, position=self.position.copy(),
            velocity=self.velocity.copy(), reference=self.command.copy(), confidence=confidence,
            waiting=waiting,
        )
        for name, value in values.items():
            self.samples[name].append(value)
        self.awaited.append(awaited)

    def _track(self) -> None:
        """Exact solution of the critically damped spring-damper over one step (command held)."""
        error = self.position - self.command
        decay = math.exp(-self.omega * self.dt)
        rate = self.velocity + self.omega * error
        self.position = self.command + (error + rate * self.dt) * decay
        self.velocity = (self.velocity - self.omega * rate * self.dt) * decay

    def _awaited(self, phase: float, available: np.ndarray) -> tuple[str, ...]:
        """The missing frames whose return alone would open the gate (all missing ones if none
        would alone)."""
        missing = [j for j in np.flatnonzero(~available) if self.movable[j]]
        opening = []
        for j in missing:
            trial = available.copy()
            trial[j] = True
            if self.gmr.evaluate(phase, trial)[1] >= self.threshold:
                opening.append(j)
        return tuple(self.frame_names[j] for j in (opening or missing))

    def result(self) -> Execution:
        """The samples so far as an :class:`Execution`."""
        s = self.samples
        waiting = np.array(s["waiting"], dtype=bool)
        wall = np.array(s["wall_time"], dtype=float)
        return Execution(
            wall_time=wall,
            phase=np.array(s["phase"], dtype=float),
            position=np.array(s["position"], dtype=float).reshape(len(wall), -1),
            velocity=np.array(s["velocity"], dtype=float).reshape(len(wall), -1),
            reference=np.array(s["reference"], dtype=float).reshape(len(wall), -1),
            confidence=np.array(s["confidence"], dtype=float),
            waiting=waiting,
            completed=self.completed,
            waits=wait_intervals(wall, waiting, self.awaited, self.frame_names),
            threshold=float(self.threshold),
            dt=self.dt,
            omega=self.omega,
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


def check_occlusions(
    occlusions: Mapping[str, Sequence[Sequence[float]]] | None,
    frame_names: Sequence[str],
    movable_frames: Sequence[str],
) -> dict[str, np.ndarray]:
    """Validated occlusions ``{frame: (n, 2) array of [w0, w1]}``; ``w1`` may be ``inf`` (an
    occlusion that never ends). ``ValueError`` for an unknown or fixed frame or a bad interval."""
    if occlusions is None:
        return {}
    if not isinstance(occlusions, Mapping):
        raise ValueError(
            f"occlusions must map frame names to lists of (w0, w1) wall-time intervals, e.g. "
            f"{{'{movable_frames[0] if movable_frames else 'frame'}': [(1.0, 6.0)]}}; got {occlusions!r}"
        )
    out = {}
    for name, intervals in occlusions.items():
        if name not in frame_names:
            raise ValueError(f"occlusions: unknown frame {name!r}; the frames are {list(frame_names)}")
        if name not in movable_frames:
            raise ValueError(f"occlusions: the {name} frame is fixed and always observed; occlude one of "
                             f"{list(movable_frames)}")
        try:
            array = np.array(intervals, dtype=float).reshape(-1, 2) if len(intervals) else np.zeros((0, 2))
            if array.size != 2 * len(intervals):
                raise ValueError
        except (TypeError, ValueError):
            raise ValueError(
                f"occlusions of {name!r} must be a list of (w0, w1) pairs, e.g. [(1.0, 6.0)]; "
                f"got {intervals!r}"
            ) from None
        for w0, w1 in array:
            if not math.isfinite(w0) or math.isnan(w1) or w1 == -math.inf:
                raise ValueError(
                    f"occlusion ({w0}, {w1}) of {name!r}: w0 must be finite and w1 finite or inf"
                )
            if w1 < w0:
                raise ValueError(
                    f"occlusion ({w0:g}, {w1:g}) of {name!r} ends before it starts; need w0 <= w1"
                )
        out[name] = array
    return out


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
) -> Execution:
    """Run a :class:`RobotStepper` until it completes or ``max_duration`` (s) of wall time.

    ``observed_at(phase) -> (P,)`` bool is the session's availability (flags and windows);
    ``occlusions`` (from :func:`check_occlusions`) removes frames in wall-time intervals.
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

    def seen_at(wall: float) -> Callable[[float], np.ndarray]:
        def available(phase: float) -> np.ndarray:
            seen = np.array(observed_at(phase), dtype=bool)
            for j, spans in columns:
                if np.any((spans[:, 0] <= wall) & (wall <= spans[:, 1])):
                    seen[j] = False
            return seen

        return available

    stepper = RobotStepper(
        gmr, seen_at(0.0)(time_range[0]), time_range, dt, threshold, omega, tolerance,
        tuple(frame_names), np.asarray(movable, dtype=bool),
    )
    while stepper.step(seen_at(stepper.wall_time), end=stepper.steps >= last_step):
        pass
    return stepper.result()


def positive(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{what} must be a positive number of seconds, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{what} must be a finite positive number, got {value!r}")
    return value
