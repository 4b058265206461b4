"""What a robot run's controller decides at a control step: the spring-damper's command, or the
LQR's gains from a plan of the remaining movement (the controllers themselves are in
:mod:`workbench.model.control`; this module only keeps their state during a run).

The LQR (:class:`LQRTracker`) plans the rest of the movement with :func:`~workbench.model.lqr_tracking`:
the reproduction at the run's remaining phases, each under the availability seen *now* at that
phase, from the robot's actual position and velocity. It plans again when what it planned with
changes (the frames, what is seen) and when it resumes after a wait. While it waits, and at the
end of the movement, it holds a point (zero velocity) with the gains of the current step: the
stationary regulator of that step's cost (:func:`~workbench.model.control.stationary_gains`),
which the plan's gains approach away from the horizon's end, and which is stable where the
finite-horizon gains are not (they fall to zero at the horizon's last step).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.model.control import (
    Tracking,
    lqr_tracking,
    policy_step,
    spring_damper_gains,
    spring_damper_step,
    stationary_gains,
)

__all__ = ["Control", "LQRTracker", "SpringDamperTracker", "availability_over"]


@dataclass(frozen=True)
class Control:
    """What the robot does over one control step: ``u = -Kp x - Kv v - k`` (the LQR) or the
    spring-damper pulling to ``command``.

    Attributes
    ----------
    command : (D,) the point it tracks or holds (what a sample records as its reference)
    stiffness, damping : (D, D);  feedforward : (D,) or None (the spring-damper: exact step)
    """

    command: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    feedforward: np.ndarray | None = None


def availability_over(available_at: Callable, phases: np.ndarray) -> np.ndarray:
    """``(n, P)`` bool: ``available_at`` at each phase (vectorised when it has ``over``)."""
    over = getattr(available_at, "over", None)
    if over is not None:
        return np.asarray(over(phases), dtype=bool)
    return np.array([np.asarray(available_at(float(p)), dtype=bool) for p in phases])


class SpringDamperTracker:
    """The critically damped spring-damper of natural frequency ``omega`` (rad/s)."""

    name = "spring_damper"

    def __init__(self, omega: float, n_outputs: int) -> None:
        self.omega = omega
        self.stiffness, self.damping = spring_damper_gains(omega, n_outputs)

    def control(self, run: Any, available_at: Callable, reference: np.ndarray, waiting: bool) -> Control:
        """Track ``reference``; while waiting keep the last command."""
        command = run.command if waiting else reference
        return Control(command, self.stiffness, self.damping)

    def move(self, position, velocity, control: Control, dt: float) -> tuple[np.ndarray, np.ndarray]:
        return spring_damper_step(position, velocity, control.command, self.omega, dt)


@dataclass(frozen=True)
class _Plan:
    gmr: Any
    key: Any
    base: int
    available: np.ndarray
    tracking: Tracking
    covariance: np.ndarray


def _same_memory(planned: Any, active: Any) -> bool:
    """Whether two reference fields hold the same remembered frames from the same sightings
    (:mod:`workbench.session.run_memory`): a plan made with one serves the other."""
    key = getattr(planned, "memory_key", None)
    return key is not None and key == getattr(active, "memory_key", None)


class LQRTracker:
    """The LQR of :func:`~workbench.model.lqr_tracking` over the run's phase grid ``phases (N,)``
    with control cost ``r`` and step ``dt``."""

    name = "lqr"

    def __init__(self, control_cost: float, dt: float, phases: np.ndarray) -> None:
        self.control_cost, self.dt = float(control_cost), float(dt)
        self.phases = np.asarray(phases, dtype=float)
        self._plan: _Plan | None = None
        self._hold_target: np.ndarray | None = None
        self._holds: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._holds_gmr: Any = None
        self._last_hold: tuple[np.ndarray, np.ndarray] | None = None
        self._plan_covariance: tuple[int, np.ndarray] | None = None
        self.plans = 0  # how many times it planned (the tests read it)

    def control(self, run: Any, available_at: Callable, reference: np.ndarray, waiting: bool) -> Control:
        """The control at the run's current phase index ``run.phase_index``."""
        k, last = run.phase_index, len(self.phases) - 1
        if waiting or k >= last:
            if waiting:
                if self._hold_target is None:
                    self._hold_target = run.position.copy()
                target = self._hold_target
                self._plan = None  # it resumes from the actual state: a new plan
            else:
                self._hold_target, target = None, reference
            kp, kv = self._hold_gains(run.active, min(k, last), available_at)
            return Control(target, kp, kv, -(kp @ target))
        self._hold_target = None
        plan = self._current_plan(run, k, available_at)
        kp, kv, ff = plan.tracking.gains(k - plan.base)
        return Control(reference, kp, kv, ff)

    def move(self, position, velocity, control: Control, dt: float) -> tuple[np.ndarray, np.ndarray]:
        return policy_step(position, velocity, control.stiffness, control.damping, control.feedforward, dt)

    def _current_plan(self, run: Any, k: int, available_at: Callable) -> _Plan:
        """The plan in force at phase index ``k``, made anew if what it assumed has changed."""
        plan = self._plan
        key = getattr(available_at, "key", None)
        current = plan is not None and (plan.gmr is run.active or _same_memory(plan.gmr, run.active))
        if current and 0 <= k - plan.base < len(plan.tracking.feedforward):
            if key is not None and key == plan.key:
                return plan
            if key is None:
                now = availability_over(available_at, self.phases[k:])
                if np.array_equal(now, plan.available[k - plan.base:k - plan.base + len(now)]):
                    return plan
        available = availability_over(available_at, self.phases[k:])
        costed = available.copy()
        if not costed[0].any():  # x_k is given: its cost is a constant, any frame will do
            costed[0] = costed[1]
        seen = costed.any(axis=1)
        end = len(seen) if seen.all() else int(np.argmin(seen))  # plan up to a phase with no frame
        rep = run.active.reproduce(self.phases[k:k + end], costed[:end])
        tracking = lqr_tracking(
            rep, dt=self.dt, control_cost=self.control_cost, start=run.position, velocity=run.velocity
        )
        self._plan = _Plan(run.active, key, k, available[:end], tracking, rep.covariance)
        self._plan_covariance = (k, rep.covariance)
        self.plans += 1
        return self._plan

    def _hold_gains(self, gmr: Any, k: int, available_at: Callable) -> tuple[np.ndarray, np.ndarray]:
        """The stationary gains of the cost at phase index ``k`` under what is seen now (the
        last ones used when no frame is seen there)."""
        phase = self.phases[k]
        seen = np.asarray(available_at(float(phase)), dtype=bool)
        if not seen.any():
            if self._last_hold is not None:
                return self._last_hold
            if self._plan_covariance is None:
                raise ValueError("no frame is seen where the robot holds; observe a frame first")
            base, cov = self._plan_covariance  # the cost the last plan had here
            return stationary_gains(cov[min(max(k - base, 0), len(cov) - 1)], self.dt, self.control_cost)
        if self._holds_gmr is not gmr:  # the frames moved: the costs are others
            self._holds, self._holds_gmr = {}, gmr
        key = (k, seen.tobytes())
        gains = self._holds.get(key)
        if gains is None:
            cov = gmr.reproduce(np.array([phase]), seen[None]).covariance[0]
            gains = stationary_gains(cov, self.dt, self.control_cost)
            self._holds[key] = gains
        self._last_hold = gains
        return gains
