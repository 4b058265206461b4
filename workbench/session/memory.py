"""Remembered frames in a Session (issue 23): a frame that is not seen is held where it was last
seen, with an uncertainty that grows with the time since, instead of being dropped (the paper).

* :meth:`MemoryMixin.set_remember` ("remember when occluded", per movable frame, an event) and
  :attr:`MemoryMixin.remembered` read it. Off by default: without it everything is the paper.
* The planned reproduction (:attr:`~workbench.session.outputs.OutputsMixin.reproduction`) uses
  :func:`workbench.model.fill_gaps` with ``motion="static"`` and ``online=True`` on the frames'
  availability: a remembered frame that is not seen at a step (outside its window) is held at its
  last sighting before that step, observed with ``pose_covariance = q (t - t_a) I``, and the model
  uses it as ``A Z^Sigma A^T + pose_covariance``. Online, because that is what a robot can do (the
  robot run's memory is online too, :mod:`workbench.session.run_memory`, so the plan previews the
  run): a frame is remembered only after it was seen, never before its window opens. A remembered
  frame whose "observed" box is unticked counts as seen at the first step (where it was placed)
  and unseen from then on: unticking it means "occluded once the movement starts".
* :attr:`MemoryMixin.memory` holds the estimated steps, the poses and the ``pose_covariance`` over
  time; :meth:`MemoryMixin.remembered_pose` one frame's at a time (what a view draws as a ghost);
  :attr:`MemoryMixin.dropped_reproduction` the paper's reproduction with those frames dropped
  (the comparison path).
* :meth:`MemoryMixin.set_fill_gaps` ("fill gaps before training", off by default, an event)
  refits the model on the demonstrations with their gaps filled (:func:`training_demos`:
  ``fill_gaps(demo, motion="static")`` offline, since a recorded demonstration is known on both
  sides of a gap); the model then weighs each estimated pose by how well it is known
  (``pose_training.py``). Model-size selection and cross-validation use the demonstrations as
  recorded.
* :attr:`MemoryMixin.memory_noise` is the diffusion ``q``: the floor of ``fill_gaps``' default
  (``memory_noise.NOISE_FLOOR``), so that a frame unseen for the task's whole duration drifts by
  5 % of the demonstrations' spread (one standard deviation). It is a property of the dataset,
  the same for the plan and the robot run, and does not change when a frame is moved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.model import Reproduction, TaskParameters, fill_gaps
from workbench.model.memory_noise import NOISE_FLOOR
from workbench.session.checks import flag as check_flag
from workbench.session.checks import number
from workbench.session.journal import operation
from workbench.session.state import Part

__all__ = [
    "Memory", "MemoryMixin", "RememberedPose", "memory_diffusion", "position_data_dims", "training_demos",
]


@dataclass(frozen=True)
class Memory:
    """The remembered frames of the planned reproduction.

    Attributes
    ----------
    t : (T,) the reproduction's times
    estimated : (T, P) bool, the steps where a remembered frame is not seen and is used at its
        remembered pose with an uncertainty (``fill_gaps``' filled steps)
    held : (T, P) bool, where the reproduction uses a remembered frame the paper drops: the
        estimated steps and, for an unticked frame, its sighting at the first step
    last_seen : (T, P) float, the time of the sighting a held step holds (NaN elsewhere)
    variance : (T, P) float, the per-axis variance of the frame origin's position (0 elsewhere)
    task : the task parameters the reproduction uses (``pose_covariance (T, P, d, d)`` or None)
    """

    t: np.ndarray
    estimated: np.ndarray
    held: np.ndarray
    last_seen: np.ndarray
    variance: np.ndarray
    task: TaskParameters

    @property
    def pose_covariance(self) -> np.ndarray | None:
        """``(T, P, d, d)``: ``variance * I`` on the position block of each estimated step."""
        return self.task.pose_covariance


@dataclass(frozen=True)
class RememberedPose:
    """Where a remembered, unseen frame is held at one time.

    Attributes
    ----------
    pose : the frame's pose as :attr:`~workbench.session.frames.FramesMixin.poses` gives it
    covariance : (k, k) the covariance of its origin's position (``task.position_dims``)
    last_seen : float, the time it was last seen
    """

    pose: tuple[float, ...]
    covariance: np.ndarray
    last_seen: float

    @property
    def radius(self) -> float:
        """The 1-sigma radius of the (isotropic) position uncertainty."""
        return float(np.sqrt(self.covariance[0, 0]))


def position_data_dims(task) -> list[int] | None:
    """The data dimensions (time is 0) of a frame origin's position: ``task.position_dims + 1``
    (a heading is not a position: ``fill_gaps`` holds it and gives it no variance); None (every
    output) without a task."""
    return None if task is None else [1 + int(i) for i in task.position_dims]


def memory_diffusion(demos, duration: float, position_dims: list[int] | None = None) -> float:
    """``(NOISE_FLOOR scale)^2 / duration``: ``scale`` is the root-mean-square distance of the
    demonstrations' positions (data dimensions ``position_dims``, default every output) from
    their mean (1 if they do not spread)."""
    columns = slice(1, None) if position_dims is None else list(position_dims)
    points = np.concatenate([np.asarray(d.data, dtype=float)[:, columns] for d in demos])
    spread = float(np.sqrt(np.mean(np.sum((points - points.mean(0)) ** 2, axis=1))))
    scale = spread if spread > 0 else 1.0
    return (NOISE_FLOOR * scale) ** 2 / max(float(duration), 1e-300)


def training_demos(demos, fill: bool, position_dims: list[int] | None = None) -> list:
    """``demos`` as the model is trained on them: with their gaps filled when ``fill`` (offline,
    ``motion="static"``, the noise estimated from each demonstration's sightings, the positions
    in data dimensions ``position_dims``, see :func:`position_data_dims`)."""
    if not fill:
        return list(demos)
    return [fill_gaps(demo, motion="static", online=False, position_dims=position_dims) for demo in demos]


class MemoryMixin:
    """"Remember when occluded" and "fill gaps before training"."""

    STATE = {
        "remember": Part("per movable frame: held at its last pose when not seen", group="frames",
                         recorded="remember", load=bool, live=True),
        "fill_training": Part("whether the model is trained with the gaps filled", group="model",
                              recorded="fill_gaps", restore="set_fill_gaps", default=False),
    }

    @property
    def remembered(self) -> dict[str, bool]:
        """``{name: bool}`` per movable frame: held at its last pose when not seen."""
        return dict(self.state.remember)

    @property
    def memory_position_dims(self) -> list[int]:
        """The data dimensions of a frame origin's position (:func:`position_data_dims`)."""
        return position_data_dims(self.task)

    @property
    def memory_noise(self) -> np.ndarray:
        """``(P,)`` the static memory's diffusion ``q`` (units^2 per second) of each frame."""
        q = self.outputs.get(
            "memory_noise",
            lambda: memory_diffusion(self.state.demoset.demos, self.task.duration, self.memory_position_dims),
        )
        return np.full(len(self.frame_names), q)

    @operation(undoes="the frame's remember option", text=lambda a: (
        f"{a['name']} {'remembered' if a['flag'] else 'dropped (the paper)'} when not seen"))
    def set_remember(self, name: str, flag: bool) -> None:
        """Remember frame ``name`` when it is not seen (True) or drop it there as the paper (False)."""
        with self.lock:
            self.check_frame(name)
            value = check_flag(flag, "flag")
            self.state.set(remember={**self.state.remember, name: value})
            self.emit("set_remember", {"name": name, "flag": value})

    @property
    def fill_gaps_before_training(self) -> bool:
        """Whether the model is trained on the demonstrations with their gaps filled."""
        return bool(self.state.fill_training)

    @operation(undoes="the fill-gaps option", text=lambda a: (
        f"fill gaps before training {'on' if a['flag'] else 'off'}; the model refitted"))
    def set_fill_gaps(self, flag: bool, progress=None) -> None:
        """Train on the demonstrations with the unseen steps of each frame filled (True; estimated
        poses weighed by how well they are known) or as recorded, the paper (False); refits
        (``progress`` as in :meth:`refit`)."""
        value = check_flag(flag, "flag")
        with self.fit_lock:
            with self.lock:
                demoset, settings, key = self.state.demoset, dict(self.state.settings), self.dataset_key
            fitted = self.fit_model(demoset, settings, fill=value, progress=progress, key=key)
            with self.lock:
                if self.state.demoset is not demoset:
                    raise ValueError("the demonstrations changed while the model was being fitted; try again")
                self.state.set(fill_training=value, model=fitted.model, bic=fitted.bic)
                self.emit("set_fill_gaps", {"flag": value})

    @property
    def memory(self) -> Memory:
        """The planned reproduction's remembered frames (cached with the reproduction)."""
        return self.outputs.get("memory", self._compute_memory)

    def remembered_pose(self, name: str, t: float | None = None) -> RememberedPose | None:
        """Where frame ``name`` is held at time ``t`` (default: the playback time; the step at or
        before it), or None where the reproduction does not hold it (seen, not remembered, or not
        seen yet). An unticked frame at the first step is held with a zero covariance."""
        with self.lock:
            self.check_frame(name, movable=False)
            t = self.state.time if t is None else number(t, "t")
            memory = self.memory
            n = int(np.clip(np.searchsorted(memory.t, t, side="right") - 1, 0, len(memory.t) - 1))
            j = self.frame_names.index(name)
            if not memory.held[n, j]:
                return None
            dims = [1 + i for i in self.task.position_dims]
            covariance = memory.task.pose_covariance[n, j][np.ix_(dims, dims)].copy()
            return RememberedPose(tuple(self.state.poses[name]), covariance, float(memory.last_seen[n, j]))

    @property
    def dropped_reproduction(self) -> Reproduction:
        """The paper's reproduction: the same frames, with the remembered ones dropped where they
        are not seen (the same object as :attr:`reproduction` when nothing is remembered)."""
        with self.lock:
            if not self.memory.held.any():
                return self.reproduction
            return self.outputs.get("dropped", self._compute_dropped)

    def _compute_dropped(self) -> Reproduction:
        return self.reproduce(self.task_parameters(self.grid, self.current_availability()))

    def _compute_memory(self) -> Memory:
        t, available = self.grid, self.current_availability()
        remembered = self.state.remember
        if not any(remembered.values()):  # nothing remembered (the default): the paper's frames
            return self._no_memory(t, available)
        remember = np.array([bool(remembered.get(n, False)) for n in self.frame_names])
        sightings = np.array(available)
        unseen = remember & ~sightings.any(axis=0)
        sightings[0, unseen] = True  # unticked: seen where it was placed, at the start
        T, P = available.shape
        if not (remember & ~sightings.all(axis=0)).any():
            return self._no_memory(t, available)
        seen_task = self.task_parameters(t, sightings)
        filled = fill_gaps(seen_task, motion="static", online=True, times=t, process_noise=self.memory_noise,
                           position_dims=self.memory_position_dims)
        estimated = filled.available & ~sightings & remember
        if not estimated.any():
            return self._no_memory(t, available)
        cov = np.where(estimated[..., None, None], filled.pose_covariance, 0.0)
        task = TaskParameters(filled.A, filled.b, sightings | estimated, pose_covariance=cov)
        held = task.available & ~available
        last = np.maximum.accumulate(np.where(sightings, np.arange(T)[:, None], -1), axis=0)
        last_seen = np.where(held, t[np.maximum(last, 0)], np.nan)
        return Memory(t, estimated, held, last_seen, np.where(estimated, cov[..., 1, 1], 0.0), task)

    def _no_memory(self, t: np.ndarray, available: np.ndarray) -> Memory:
        """The :class:`Memory` that holds no frame: the frames as observed (``available (T, P)``)."""
        T, P = available.shape
        nothing = np.zeros((T, P), dtype=bool)
        return Memory(t, nothing, nothing, np.full((T, P), np.nan), np.zeros((T, P)),
                      self.task_parameters(t, available))
