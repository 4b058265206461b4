"""The task frames of a Session: their poses, observed flags and observation windows.

* :meth:`FramesMixin.move_frame`, :meth:`FramesMixin.set_observed` and
  :meth:`FramesMixin.set_observation_window` change them (each one event); fixed frames (the
  dust task's robot) are refused, and so is hiding a frame so that some step has no observed
  frame at all.
* :attr:`FramesMixin.poses`, :attr:`FramesMixin.observed`, :attr:`FramesMixin.windows`,
  :meth:`FramesMixin.availability` and :meth:`FramesMixin.is_observed_at` read them; the
  availability (the paper's ``V_n``) is cached per state of the flags and windows, and the task
  parameters of the current poses are what the reproductions are computed from.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from workbench.session.checks import flag as check_flag
from workbench.session.checks import number

__all__ = ["FramesMixin"]


class FramesMixin:
    """The frames' views and operations; the state (``_poses``, ``_observed``, ``_windows``,
    ``_t``, ``_time``, ``_lock``) lives in :class:`workbench.session.core.Session`."""

    # -- state (read-only views) ------------------------------------------------------------
    @property
    def poses(self) -> dict[str, tuple[float, ...]]:
        """``{name: (x, y, yaw)}`` in the task's units, yaw in ``[-pi, pi)``; for a 3D task
        (``task.kind == "spatial"``) ``{name: (x, y, z, qw, qx, qy, qz)}``, a unit quaternion
        with ``qw >= 0`` (``task.rpy(pose)`` gives its roll, pitch, yaw)."""
        with self._lock:
            return dict(self._poses)

    @property
    def observed(self) -> dict[str, bool]:
        with self._lock:
            return dict(self._observed)

    @property
    def windows(self) -> dict[str, tuple[float, float]]:
        """``{name: (t0, t1)}``: a frame is observed where ``t0 <= t <= t1`` (and its flag is set)."""
        with self._lock:
            return dict(self._windows)

    def availability(self) -> np.ndarray:
        """``(T, P)`` bool: where each frame is observed (flag and window)."""
        with self._lock:
            return self._availability().copy()

    def is_observed_at(self, name: str, t: float | None = None) -> bool:
        """Whether frame ``name`` is observed at time ``t`` (default: the playback time)."""
        with self._lock:
            self._check_frame(name, movable=False)
            if name not in self.movable_frames:
                return True
            t = self._time if t is None else number(t, "t")
            t0, t1 = self._windows[name]
            return bool(self._observed[name] and t0 <= t <= t1)

    # -- operations -----------------------------------------------------------------------------
    def move_frame(
        self,
        name: str,
        x: float | None = None,
        y: float | None = None,
        yaw: float | None = None,
        *,
        z: float | None = None,
        roll: float | None = None,
        pitch: float | None = None,
        quaternion: Sequence[float] | None = None,
    ) -> None:
        """Move a frame; only the coordinates given change, the others keep their value.

        A planar task's frames move along ``x``, ``y`` (within the workspace, the dust task's
        table) and ``yaw`` (radians, wrapped to ``[-pi, pi)``); ``z``, ``roll``, ``pitch`` or a
        ``quaternion`` are refused there. A 3D task's frames (``task.kind == "spatial"``) move
        along ``x``, ``y``, ``z`` (within the workspace and the height range) and ``roll``,
        ``pitch``, ``yaw`` (radians, extrinsic x-y-z: ``R = R_z(yaw) R_y(pitch) R_x(roll)``; the
        angles not given are kept), or to a whole ``quaternion = (qw, qx, qy, qz)``.
        """
        given = {"x": x, "y": y, "z": z, "roll": roll, "pitch": pitch, "yaw": yaw}
        changes: dict[str, Any] = {k: number(v, k) for k, v in given.items() if v is not None}
        if quaternion is not None:
            try:
                changes["quaternion"] = [number(v, "quaternion") for v in quaternion]
            except TypeError:
                raise ValueError(f"quaternion must be 4 numbers (qw, qx, qy, qz): {quaternion!r}") from None
        with self._lock:
            self._check_frame(name)
            pose = self.task.moved_pose(name, self._poses[name], changes)
            self._poses[name] = pose
            self._bump(frames=True)
            self._emit("move_frame", {"name": name, **self.task.move_arguments(pose)})

    def set_observed(self, name: str, flag: bool) -> None:
        """Show (True) or hide (False) a frame from the model (the paper's missing frame)."""
        with self._lock:
            self._check_frame(name)
            value = check_flag(flag, "flag")
            self._check_some_frame_observed({**self._observed, name: value}, self._windows, name)
            self._observed[name] = value
            self._bump(frames=True)
            self._emit("set_observed", {"name": name, "flag": value})

    def set_observation_window(self, name: str, t0: float, t1: float) -> None:
        """Observe frame ``name`` only for ``t0 <= t <= t1`` (``t_start <= t0 < t1 <= t_end``)."""
        with self._lock:
            self._check_frame(name)
            t0, t1 = number(t0, "t0"), number(t1, "t1")
            start, end = self.time_range
            if not start <= t0 < t1 <= end:
                raise ValueError(
                    f"observation window ({t0}, {t1}) of {name!r} is invalid; "
                    f"need {start:g} <= t0 < t1 <= {end:g} s"
                )
            self._check_some_frame_observed(self._observed, {**self._windows, name: (t0, t1)}, name)
            self._windows[name] = (t0, t1)
            self._bump(frames=True)
            self._emit("set_observation_window", {"name": name, "t0": t0, "t1": t1})

    # -- internals ------------------------------------------------------------------------------
    def _default_frames(self) -> tuple[dict, dict, dict]:
        """Default ``(poses, observed, windows)`` of the frames."""
        task = self.task
        poses = task.default_poses
        return (
            {n: task.canonical_pose(poses[n]) for n in task.frame_names},
            {n: True for n in task.frame_names},
            {n: tuple(float(v) for v in task.time_range) for n in task.frame_names},
        )

    def _is_default_state(self) -> bool:
        return (self._poses, self._observed, self._windows) == self._default_frames()

    def _check_frame(self, name: Any, movable: bool = True) -> None:
        if name not in self.frame_names:
            raise ValueError(f"unknown frame {name!r}; the frames are {list(self.frame_names)}")
        if movable and name not in self.movable_frames:
            raise ValueError(
                f"the {name} frame is fixed and always observed; "
                f"move or hide one of {list(self.movable_frames)}"
            )

    def _availability_of(
        self, observed: Mapping[str, Any], windows: Mapping, t: np.ndarray | None = None
    ) -> np.ndarray:
        """``(T, P)`` availability at times ``t`` (default: the reproduction grid): each frame's
        flag (a bool, or one per time) within its window; fixed frames always observed."""
        t = self._t if t is None else t
        names = self.frame_names
        t0 = np.array([windows[n][0] for n in names])
        t1 = np.array([windows[n][1] for n in names])
        flags = np.stack(
            [np.broadcast_to(np.asarray(observed[n], dtype=bool), t.shape) for n in names], axis=1
        )
        available = flags & (t[:, None] >= t0) & (t[:, None] <= t1)
        for name in self.task.fixed_frames:
            available[:, names.index(name)] = True
        return available

    def _availability(self) -> np.ndarray:
        """The current ``(T, P)`` availability, read-only, computed once per state of the
        observed flags and windows (a drag, which changes neither, reads it for the
        reproduction, the novelty, the comparison and the plots)."""
        names = self.frame_names
        key = (
            self._versions.dataset,
            tuple(bool(self._observed[n]) for n in names),
            tuple(tuple(self._windows[n]) for n in names),
        )

        def compute() -> np.ndarray:
            available = self._availability_of(self._observed, self._windows)
            available.setflags(write=False)
            return available

        return self._cached("availability", key, compute)

    def _check_some_frame_observed(self, observed: Mapping, windows: Mapping, name: str) -> None:
        """Refuse a change that would leave a step with no observed frame."""
        seen = self._availability_of(observed, windows).any(axis=1)
        if not seen.all():
            t = self._t[~seen]
            raise ValueError(
                f"hiding {name!r} there would leave no observed frame at t = {t[0]:g}..{t[-1]:g}; the "
                "model needs at least one observed frame at every step (observe another frame first)"
            )

    def _task_parameters(self, t: np.ndarray, available: np.ndarray | None = None):
        """Task parameters of the current poses (angle branch nearest the training data)."""
        flags = None if available is None else dict(zip(self.frame_names, available.T, strict=True))
        return self.task.task_parameters(self._poses, t, available=flags, reference_yaws=self._reference_yaws)
