"""The online memory of a robot run: a remembered frame that is not seen now is held where it was
last seen *in this run*, with an uncertainty that grows with the wall time since.

At every control step the run tells :class:`RunMemory` which frames it sees (:meth:`RunMemory.see`)
and the pose each has (the reference field's ``A``, ``b``); the memory keeps, per frame, the pose
and wall time of its last sighting. A remembered frame that is not seen now but was seen before is
then used with that pose and with the covariance :func:`workbench.model.fill_gaps` gives it online
(``motion="static"``: ``q (w - w_a) I`` on the origin's position, ``w_a`` the last sighting), on
the run's history of sightings; only the past is used, and a frame never seen in the run stays
unobserved. The history is compressed to each frame's last sighting, which is all the static
online memory depends on (the same result as on every step of the run).

A frame moved while it is occluded is remembered where it was seen: the robot follows the
pre-occlusion pose until the frame is seen again.

The reference of every step uses the uncertainty of that step. The LQR's plan of the rest of the
movement is made when a frame is recalled and kept while the same frames are held from the same
sightings (``memory_key`` of the field), with the uncertainty of when it was made: planning anew
at every step, as the uncertainty grows, cost ten times the run's time for a change the plan's
gains barely show (the uncertainty grows by ``q dt`` a step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.model import TaskParameters, fill_gaps
from workbench.model.field import ReferenceField

__all__ = ["Recalled", "RunMemory", "recall_step", "remembering"]


@dataclass(frozen=True)
class Recalled:
    """What the memory adds at one control step.

    Attributes
    ----------
    frames : (P,) bool, the remembered frames used with their remembered pose (not seen now)
    variance : (P,) float, the per-axis variance of each such frame's origin (0 for the others)
    field : the reference field with the remembered poses and their ``pose_covariance``
    """

    frames: np.ndarray
    variance: np.ndarray
    field: ReferenceField


class RunMemory:
    """The sightings of a run's frames and which frames are remembered.

    Parameters
    ----------
    remembered : (P,) bool, the frames remembered when not seen
    process_noise : (P,) float >= 0, the static memory's diffusion ``q`` (units^2 per second)
    position_dims : the data dimensions of a frame's origin position (``fill_gaps``'); None: all
        but time
    """

    def __init__(self, remembered: np.ndarray, process_noise: np.ndarray,
                 position_dims: list[int] | None = None) -> None:
        self.position_dims = position_dims
        self.remembered = np.asarray(remembered, dtype=bool).copy()
        self.process_noise = np.asarray(process_noise, dtype=float).copy()
        P = len(self.remembered)
        self.last_seen = np.full(P, -np.inf)  # wall time of the last sighting; -inf: never seen
        self._A: np.ndarray | None = None  # (P, d, d), (P, d): the pose at the last sighting
        self._b: np.ndarray | None = None

    def see(self, wall: float, available: np.ndarray, gmr: ReferenceField) -> None:
        """Record the frames ``available (P,)`` as seen at ``wall`` at the poses of ``gmr``."""
        seen = np.asarray(available, dtype=bool)
        if self._A is None:
            self._A, self._b = gmr.A, gmr.b
        A, b = gmr.A, gmr.b
        self._A[seen], self._b[seen] = A[seen], b[seen]
        self.last_seen[seen] = float(wall)

    def recall(self, wall: float, available: np.ndarray, gmr: ReferenceField, model: Any) -> Recalled | None:
        """The remembered frames at ``wall`` (not seen in ``available (P,)``, seen before), with
        the field that uses them; None when there are none (the run is the paper's then)."""
        frames = self.remembered & ~np.asarray(available, dtype=bool) & np.isfinite(self.last_seen)
        if not frames.any():
            return None
        variance, pose_covariance = self.uncertainty(wall, frames)
        A, b = gmr.A, gmr.b
        A[frames], b[frames] = self._A[frames], self._b[frames]
        field = ReferenceField(
            model, A, b, fusion=gmr.fusion, covariance=gmr.covariance, pose_covariance=pose_covariance
        )
        # equal while the same frames are held from the same sightings over the same poses: the
        # LQR keeps its plan then (made with the uncertainty of when it was made)
        field.memory_key = (gmr, frames.tobytes(), self.last_seen[frames].tobytes())
        return Recalled(frames, variance, field)

    def uncertainty(self, wall: float, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``fill_gaps(online=True)`` on the sightings so far: the per-axis variance ``(P,)`` and
        the ``pose_covariance (P, d, d)`` of ``frames (P,)`` at ``wall`` (zero for the others).

        The history given to ``fill_gaps`` has one step per distinct last-sighting time of those
        frames and one for ``wall``, where they are not seen; the other frames are left out (an
        always-seen placeholder frame keeps every step of it with an observed frame)."""
        sightings = np.unique(self.last_seen[frames])
        times = np.r_[sightings, float(wall)]
        P, d = self._b.shape
        index = np.flatnonzero(frames)
        available = np.ones((len(times), len(index) + 1), dtype=bool)
        available[:, :-1] = self.last_seen[index][None] == times[:, None]
        A = np.concatenate([self._A[index], np.eye(d)[None]])
        b = np.concatenate([self._b[index], np.zeros((1, d))])
        history = TaskParameters(A, b, available, n_steps=len(times))
        filled = fill_gaps(history, motion="static", online=True, times=times,
                           process_noise=np.r_[self.process_noise[index], 0.0],
                           position_dims=self.position_dims)
        covariance = np.zeros((P, d, d))
        covariance[index] = filled.pose_covariance[-1, :-1]
        return covariance[:, 1, 1].copy(), covariance


def remembering(available_at: Any, frames: np.ndarray) -> Any:
    """``available_at`` with ``frames (P,)`` available at every phase (what a plan assumes while
    they are remembered); an :class:`~workbench.session.execution.Availability` stays one."""
    from workbench.session.execution import Availability

    frames = np.asarray(frames, dtype=bool)
    if isinstance(available_at, Availability):
        windows = available_at.windows.copy()
        windows[frames] = (-np.inf, np.inf)
        return Availability(available_at.seen | frames, available_at.fixed, windows)

    def available(phase: float) -> np.ndarray:
        return np.asarray(available_at(phase), dtype=bool) | frames

    return available


def recall_step(run: Any, available_at: Any, available: np.ndarray) -> tuple[Any, np.ndarray, Any]:
    """One control step of a :class:`~workbench.session.execution.RobotStepper` ``run``: the frames
    seen now (``available (P,)``) go into its memory, and the remembered ones not seen now are
    added (``run.active`` becomes the field that uses them; ``run.recalled`` gets the step's
    frames and variances). Returns the availability function and ``(P,)`` mask the step uses, and
    a key that changes whenever the recalled frames or their uncertainty do (None: none recalled)."""
    run.active = run.gmr
    P = len(available)
    memory = run.memory
    recalled = None
    if memory is not None:
        memory.see(run.wall_time, available, run.gmr)
        recalled = memory.recall(run.wall_time, available, run.gmr, run.gmr.model)
    if recalled is None:
        run.recalled.append((np.zeros(P, dtype=bool), np.zeros(P)))
        return available_at, available, None
    run.active = recalled.field
    run.recalled.append((recalled.frames, recalled.variance))
    key = (recalled.frames.tobytes(), recalled.variance.tobytes())
    return remembering(available_at, recalled.frames), available | recalled.frames, key
