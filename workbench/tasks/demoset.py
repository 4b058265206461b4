"""``DemoSet``: demonstrations together with the names, units and frame poses that describe them."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from workbench.model.data import Demonstration
from workbench.tasks.task import Task


@dataclass
class DemoSet:
    """A set of demonstrations and what they mean.

    Parameters
    ----------
    demos : list of Demonstration
        All with the same number of frames ``P`` and dimension ``d``.
    frame_names : (P,) sequence of str
    output_names, output_units : (d - 1,) sequences of str
        Names and units of the outputs (the columns after time).
    poses : list of dict name -> pose, one per demonstration
        Frame poses where the set has them: planar ``(x, y, yaw)`` (the dust task) or 3D
        ``(x, y, z, qw, qx, qy, qz)`` (imported bags); empty dicts otherwise.
    meta : dict
        JSON-serialisable information (how the set was made).
    task : Task or None
        The task description the set was made for (the dust task's files carry it); None when
        it is to be inferred from the frames (``workbench.tasks.planar.task_for``).
    """

    demos: list[Demonstration]
    frame_names: tuple[str, ...]
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    poses: list[dict[str, tuple[float, ...]]] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    task: Task | None = None

    def __post_init__(self) -> None:
        self.demos = list(self.demos)
        self.frame_names = tuple(str(name) for name in self.frame_names)
        self.output_names = tuple(str(name) for name in self.output_names)
        self.output_units = tuple(str(unit) for unit in self.output_units)
        if not self.demos:
            raise ValueError("demo set: no demonstrations; give at least one")
        for m, demo in enumerate(self.demos):
            if not isinstance(demo, Demonstration):
                raise ValueError(f"demo set: item {m} is a {type(demo).__name__}, not a Demonstration")
        shapes = {(demo.n_frames, demo.dim) for demo in self.demos}
        if len(shapes) > 1:
            raise ValueError(f"demo set: demonstrations disagree on (frames, dimension): {sorted(shapes)}")
        n_frames, dim = shapes.pop()
        if len(self.frame_names) != n_frames or len(set(self.frame_names)) != n_frames:
            raise ValueError(
                f"demo set: {n_frames} frames need {n_frames} distinct names, got {list(self.frame_names)}"
            )
        if len(self.output_names) != dim - 1 or len(self.output_units) != dim - 1:
            raise ValueError(
                f"demo set: dimension {dim} needs {dim - 1} output names and units, got "
                f"{list(self.output_names)} and {list(self.output_units)}"
            )
        if not self.poses:
            self.poses = [{} for _ in self.demos]
        if len(self.poses) != len(self.demos):
            raise ValueError(f"demo set: {len(self.poses)} pose dicts for {len(self.demos)} demonstrations")
        poses = []
        for m, pose in enumerate(self.poses):
            unknown = sorted(set(pose) - set(self.frame_names))
            if unknown:
                raise ValueError(f"demo set: poses of demonstration {m} name unknown frames {unknown}")
            clean = {}
            for name, value in pose.items():
                value = tuple(float(v) for v in value)
                if len(value) not in (3, 7) or not np.all(np.isfinite(value)):
                    raise ValueError(
                        f"demo set: pose of {name!r} in demonstration {m} must be 3 finite numbers "
                        "(x, y, yaw) or 7 (x, y, z, qw, qx, qy, qz)"
                    )
                clean[name] = value
            poses.append(clean)
        self.poses = poses
        self.meta = dict(self.meta)
        if self.task is not None and (
            self.task.frame_names != self.frame_names or self.task.dim != dim
        ):
            raise ValueError(
                f"demo set: the task's frames {list(self.task.frame_names)} and dimension "
                f"{self.task.dim} do not match the demonstrations' {list(self.frame_names)} and {dim}"
            )

    @property
    def n_demos(self) -> int:
        return len(self.demos)

    @property
    def n_frames(self) -> int:
        return self.demos[0].n_frames

    @property
    def dim(self) -> int:
        return self.demos[0].dim

    def reference_yaws(self) -> dict[str, float]:
        """Circular mean training yaw of each frame that has a planar pose in every demonstration.

        The mean is taken on the circle of each frame's symmetry period ``p`` (the task's
        ``FrameSpec.symmetry_period``: pi for the dust areas, 2 pi otherwise):
        ``atan2(mean sin(2 pi th / p), mean cos(2 pi th / p)) * p / (2 pi)``, so yaws straddling
        +-180 degrees (179 and -179 degrees) average to 180 degrees, not to 0. When the yaws
        cancel out (no mean direction), the first demonstration's yaw is used.

        Returns
        -------
        dict name -> float
            Radians, in ``(-p/2, p/2]``.
        """
        periods = {} if self.task is None else {f.name: f.symmetry_period for f in self.task.frames}
        names = [
            name for name in self.frame_names if all(len(pose.get(name, ())) == 3 for pose in self.poses)
        ]
        result = {}
        for name in names:
            period = float(periods.get(name, 2 * np.pi))
            yaws = np.array([pose[name][2] for pose in self.poses], dtype=float)
            phase = 2 * np.pi * yaws / period
            s, c = float(np.mean(np.sin(phase))), float(np.mean(np.cos(phase)))
            if np.hypot(s, c) < 1e-12:
                s, c = float(np.sin(phase[0])), float(np.cos(phase[0]))
            result[name] = float(np.arctan2(s, c) * period / (2 * np.pi))
        return result

    def content_sha256(self) -> str:
        """sha256 of the content: frame names and each demonstration's data, A, b, available (what
        a fit depends on; the recorder uses it to check a replay's dataset)."""
        digest = hashlib.sha256(json.dumps(list(self.frame_names)).encode())
        for demo in self.demos:
            for array in (demo.data, demo.A, demo.b, demo.available):
                array = np.ascontiguousarray(array)
                digest.update(f"{array.dtype.str}{array.shape}".encode())
                digest.update(array.tobytes())
        return digest.hexdigest()

    def unobserved_windows(self) -> list[dict[str, list[tuple[float, float]]]]:
        """Per demonstration, the time windows ``(t_first, t_last)`` in which each frame is not observed."""
        result = []
        for demo in self.demos:
            t = demo.data[:, 0]
            windows: dict[str, list[tuple[float, float]]] = {}
            for j, name in enumerate(self.frame_names):
                hidden = ~demo.available[:, j]
                if not hidden.any():
                    continue
                edges = np.flatnonzero(np.diff(np.concatenate([[0], hidden.astype(int), [0]])))
                starts, stops = edges[::2], edges[1::2]
                windows[name] = [(float(t[a]), float(t[b - 1])) for a, b in zip(starts, stops, strict=True)]
            result.append(windows)
        return result

    def stacked(self) -> Sequence[np.ndarray]:
        """``data (N, d)``, ``A (N, P, d, d)``, ``b (N, P, d)``, ``available (N, P)``, ``lengths (M,)``."""
        return (
            np.concatenate([demo.data for demo in self.demos]),
            np.concatenate([demo.A for demo in self.demos]),
            np.concatenate([demo.b for demo in self.demos]),
            np.concatenate([demo.available for demo in self.demos]),
            np.array([demo.n_steps for demo in self.demos]),
        )
