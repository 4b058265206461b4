"""The task frames of a Session: their poses, observed flags and observation windows.

* :meth:`FramesMixin.move_frame`, :meth:`FramesMixin.set_observed` and
  :meth:`FramesMixin.set_observation_window` change them (each one event); fixed frames (the
  dust task's robot) are refused, and so is hiding a frame so that some step has no observed
  frame at all.
* :attr:`FramesMixin.poses`, :attr:`FramesMixin.observed`, :attr:`FramesMixin.windows`,
  :meth:`FramesMixin.availability` and :meth:`FramesMixin.is_observed_at` read them; the
  availability (the paper's ``V_n``) is derived once per state of the flags and windows, and the
  task parameters of the current poses are what the reproductions are computed from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from workbench.session.checks import flag as check_flag
from workbench.session.checks import number
from workbench.session.journal import operation
from workbench.session.state import Part, pose_entry

__all__ = ["FramesMixin", "default_frames"]


def default_frames(task: Any) -> dict[str, dict]:
    """The frames' parts of a new session (and of Reset) for ``task``: default poses, all
    observed, full windows, none remembered."""
    poses = task.default_poses
    return {
        "poses": {n: task.canonical_pose(poses[n]) for n in task.frame_names},
        "observed": {n: True for n in task.frame_names},
        "windows": {n: tuple(float(v) for v in task.time_range) for n in task.frame_names},
        "remember": {n: False for n in task.movable_frames},
    }


def _moved(args: Mapping) -> str:
    """The words of a ``move_frame`` event."""
    if "z" in args:  # a 3D frame: position and quaternion
        q = ", ".join(f"{float(v):.2f}" for v in args.get("quaternion", ()))
        x, y, z = (float(args[k]) for k in "xyz")
        return f"{args['name']} moved to ({x:.2f}, {y:.2f}, {z:.2f}), rotation (qw, qx, qy, qz) ({q})"
    return (
        f"{args['name']} moved to ({float(args['x']):.2f}, {float(args['y']):.2f}), "
        f"yaw {math.degrees(float(args['yaw'])):.0f} deg"
    )


class FramesMixin:
    """The frames' parts of the state, their views and operations."""

    STATE = {
        "poses": Part("each frame's pose", group="frames", recorded="poses", load=pose_entry, live=True),
        "observed": Part("each frame's observed flag", group="frames", recorded="observed", load=bool,
                         live=True),
        "windows": Part("each frame's observation window (t0, t1)", group="frames", recorded="windows",
                        load=pose_entry, live=True),
    }

    # -- state (read-only views) ------------------------------------------------------------
    @property
    def poses(self) -> dict[str, tuple[float, ...]]:
        """``{name: (x, y, yaw)}`` in the task's units, yaw in ``[-pi, pi)``; for a 3D task
        (``task.kind == "spatial"``) ``{name: (x, y, z, qw, qx, qy, qz)}``, a unit quaternion
        with ``qw >= 0`` (``task.rpy(pose)`` gives its roll, pitch, yaw)."""
        return dict(self.state.poses)

    @property
    def observed(self) -> dict[str, bool]:
        return dict(self.state.observed)

    @property
    def windows(self) -> dict[str, tuple[float, float]]:
        """``{name: (t0, t1)}``: a frame is observed where ``t0 <= t <= t1`` (and its flag is set)."""
        return dict(self.state.windows)

    def availability(self) -> np.ndarray:
        """``(T, P)`` bool: where each frame is observed (flag and window)."""
        return self.current_availability().copy()

    def current_availability(self) -> np.ndarray:
        """:meth:`availability`, read-only and shared: derived once per state of the observed
        flags and windows (a drag, which changes neither, reads it for the reproduction, the
        novelty, the comparison and the plots)."""

        def compute() -> np.ndarray:
            available = self.availability_of(self.state.observed, self.state.windows)
            available.setflags(write=False)
            return available

        return self.outputs.get("availability", compute)

    def is_observed_at(self, name: str, t: float | None = None) -> bool:
        """Whether frame ``name`` is observed at time ``t`` (default: the playback time)."""
        with self.lock:
            self.check_frame(name, movable=False)
            if name not in self.movable_frames:
                return True
            t = self.state.time if t is None else number(t, "t")
            t0, t1 = self.state.windows[name]
            return bool(self.state.observed[name] and t0 <= t <= t1)

    # -- operations -----------------------------------------------------------------------------
    @operation(undoes="the frame's move", text=_moved)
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
        with self.lock:
            self.check_frame(name)
            poses = self.state.poses
            pose = self.task.moved_pose(name, poses[name], changes)
            self.state.set(poses={**poses, name: pose})
            self.emit("move_frame", {"name": name, **self.task.move_arguments(pose)})

    @operation(undoes="the frame's observed flag",
               text=lambda a: f"{a['name']} {'observed' if a['flag'] else 'not observed'}")
    def set_observed(self, name: str, flag: bool) -> None:
        """Show (True) or hide (False) a frame from the model (the paper's missing frame)."""
        with self.lock:
            self.check_frame(name)
            value = check_flag(flag, "flag")
            observed = {**self.state.observed, name: value}
            self.check_some_frame_observed(observed, self.state.windows, name)
            self.state.set(observed=observed)
            self.emit("set_observed", {"name": name, "flag": value})

    @operation(undoes="the frame's window", text=lambda a: (
        f"{a['name']} observed from {float(a['t0']):.2f} s to {float(a['t1']):.2f} s only"))
    def set_observation_window(self, name: str, t0: float, t1: float) -> None:
        """Observe frame ``name`` only for ``t0 <= t <= t1`` (``t_start <= t0 < t1 <= t_end``)."""
        with self.lock:
            self.check_frame(name)
            t0, t1 = number(t0, "t0"), number(t1, "t1")
            start, end = self.time_range
            if not start <= t0 < t1 <= end:
                raise ValueError(
                    f"observation window ({t0}, {t1}) of {name!r} is invalid; "
                    f"need {start:g} <= t0 < t1 <= {end:g} s"
                )
            windows = {**self.state.windows, name: (t0, t1)}
            self.check_some_frame_observed(self.state.observed, windows, name)
            self.state.set(windows=windows)
            self.emit("set_observation_window", {"name": name, "t0": t0, "t1": t1})

    # -- checks and derived values ------------------------------------------------------------
    default_frames = staticmethod(default_frames)

    def check_frame(self, name: Any, movable: bool = True) -> None:
        """``ValueError`` unless ``name`` is a frame (one the user may move, if ``movable``)."""
        if name not in self.frame_names:
            raise ValueError(f"unknown frame {name!r}; the frames are {list(self.frame_names)}")
        if movable and name not in self.movable_frames:
            raise ValueError(
                f"the {name} frame is fixed and always observed; "
                f"move or hide one of {list(self.movable_frames)}"
            )

    def availability_of(
        self, observed: Mapping[str, Any], windows: Mapping, t: np.ndarray | None = None
    ) -> np.ndarray:
        """``(T, P)`` availability at times ``t`` (default: the reproduction grid): each frame's
        flag (a bool, or one per time) within its window; fixed frames always observed."""
        t = self.grid if t is None else t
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

    def check_some_frame_observed(self, observed: Mapping, windows: Mapping, name: str) -> None:
        """Refuse a change that would leave a step with no observed frame."""
        seen = self.availability_of(observed, windows).any(axis=1)
        if not seen.all():
            t = self.grid[~seen]
            raise ValueError(
                f"hiding {name!r} there would leave no observed frame at t = {t[0]:g}..{t[-1]:g}; the "
                "model needs at least one observed frame at every step (observe another frame first)"
            )

    def task_parameters(self, t: np.ndarray, available: np.ndarray | None = None, poses=None):
        """Task parameters of the frames at ``poses`` (default: the current ones) at times ``t``
        (angle branch nearest the training data), observed where ``available (T, P)`` (default
        everywhere)."""
        poses = self.state.poses if poses is None else poses
        return self.task.task_parameters(poses, t, available=available, reference_yaws=self.reference_yaws)
