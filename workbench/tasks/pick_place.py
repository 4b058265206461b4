"""A seeded 3D pick-and-place demonstrator, recorded as ROS bags (the bundled 3D example).

A tool starts above the robot base, goes down onto a cup, lifts it and sets it down above a box.
Each scene places the cup and the box at their own 3D positions and rotations (about all three
axes); the approach is along each object's own z axis. The recording has a realistic transform
tree::

    world -> camera  (static, /tf_static)     camera -> cup, camera -> box  (/tf, ~30 Hz)
    world -> base    (static, /tf_static)     base -> tool                  (/tf, ~100 Hz)

and the camera loses the cup for about a second while the arm passes in front of it. Stamps carry
a little jitter, and the tracked poses optional noise. ``Recording`` keeps the ground truth:
the tool's true path at its published stamps, the objects' true poses and the camera's dropout.
``write_bags`` records scenes as ROS 2 bag folders (sqlite3 or mcap) or ROS 1 ``.bag`` files.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.model import Demonstration, TaskParameters
from workbench.tasks.demoset import DemoSet

WORLD, CAMERA, BASE, TOOL, CUP, BOX = "world", "camera", "base", "tool", "cup", "box"
FRAMES = (BASE, CUP, BOX)
"""The task frames of the example: the fixed robot base (always observed) and the two objects."""
TOOL_RATE = 100.0
CAMERA_RATE = 30.0
CAMERA_POSITION = np.array([1.3, 0.15, 1.1])
CAMERA_ROTATION = Rotation.from_euler("xyz", [-2.4, 0.15, 1.65])
"""The camera stands in front of the table, looking back and down at it (rotated about all axes)."""
BASE_POSITION = np.array([0.0, 0.0, 0.05])
BASE_ROTATION = Rotation.from_euler("z", 0.3)
TOOL_ROTATION = Rotation.from_euler("x", np.pi)
"""The tool points down throughout."""
HOME = np.array([0.2, 0.0, 0.45])
DURATION = 4.8
"""Seconds of one demonstration (before any ``duration`` stretch)."""
VIA_POINTS = (
    (0.0, None, (0.0, 0.0, 0.0)),
    (1.2, CUP, (0.0, 0.0, 0.12)),
    (1.8, CUP, (0.0, 0.0, 0.03)),
    (2.1, CUP, (0.0, 0.0, 0.03)),
    (2.6, CUP, (0.0, 0.0, 0.12)),
    (4.0, BOX, (0.0, 0.0, 0.15)),
    (4.6, BOX, (0.0, 0.0, 0.05)),
    (DURATION, BOX, (0.0, 0.0, 0.05)),
)
"""``(time, frame, offset)``: the tool reaches ``offset`` in ``frame`` (None: ``HOME`` in the world)
at ``time``, moving between them with minimum-jerk profiles."""
START_NS = 1_700_000_000 * 1_000_000_000


@dataclass(frozen=True, eq=False)
class Scene:
    """Where the cup and the box stand (in the world) and when the camera loses the cup.

    Attributes
    ----------
    cup_position, box_position : (3,) arrays, metres
    cup_rotation, box_rotation : scipy Rotation
    dropout : (start, stop), seconds from the first tool sample (before any ``duration`` stretch)
    """

    cup_position: np.ndarray
    cup_rotation: Rotation
    box_position: np.ndarray
    box_rotation: Rotation
    dropout: tuple[float, float]

    def pose(self, frame: str) -> tuple[np.ndarray, Rotation]:
        """True pose of ``frame`` (one of ``FRAMES``) in the world: position (3,) and rotation."""
        return {
            BASE: (BASE_POSITION, BASE_ROTATION),
            CUP: (self.cup_position, self.cup_rotation),
            BOX: (self.box_position, self.box_rotation),
        }[frame]

    def tool_position(self, t: np.ndarray, duration: float = DURATION) -> np.ndarray:
        """True tool position ``(T, 3)`` in the world at times ``t (T,)`` from its first sample."""
        scale = duration / DURATION
        knots = np.array([v[0] for v in VIA_POINTS]) * scale
        points = np.array([
            HOME if frame is None else self.pose(frame)[0] + self.pose(frame)[1].apply(offset)
            for _, frame, offset in VIA_POINTS
        ])
        t = np.clip(np.asarray(t, dtype=float), 0.0, knots[-1])
        i = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        tau = (t - knots[i]) / (knots[i + 1] - knots[i])
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)  # minimum jerk
        return points[i] + s[:, None] * (points[i + 1] - points[i])

    def task_parameters(self, n_steps: int, frames: Sequence[str] = FRAMES) -> TaskParameters:
        """The scene's frames, every one observed, for ``n_steps`` steps (to reproduce it)."""
        A, b = frame_matrices(self, frames)
        return TaskParameters(A, b, n_steps=n_steps)


def frame_matrices(scene: Scene, frames: Sequence[str] = FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """``A (P, 4, 4) = blockdiag(1, R)`` and ``b (P, 4) = (0, p)`` of the true frame poses."""
    A = np.zeros((len(frames), 4, 4))
    b = np.zeros((len(frames), 4))
    A[:, 0, 0] = 1.0
    for j, frame in enumerate(frames):
        position, rotation = scene.pose(frame)
        A[j, 1:, 1:] = rotation.as_matrix()
        b[j, 1:] = position
    return A, b


def sample_scene(rng: np.random.Generator) -> Scene:
    """A cup on the right, a box on the left, each turned about its vertical by up to 45 degrees
    and tilted by up to 20 degrees about the other two axes; the camera loses the cup for
    0.9-1.1 s from 0.9-1.6 s."""

    def rotation() -> Rotation:
        return Rotation.from_euler("zyx", [rng.uniform(-0.8, 0.8), *rng.uniform(-0.35, 0.35, 2)])

    cup_position = np.array([rng.uniform(0.35, 0.6), rng.uniform(-0.4, -0.1), rng.uniform(0.0, 0.12)])
    cup_rotation = rotation()
    box_position = np.array([rng.uniform(0.3, 0.55), rng.uniform(0.15, 0.45), rng.uniform(0.0, 0.12)])
    box_rotation = rotation()
    start = rng.uniform(0.9, 1.6)
    dropout = (start, start + rng.uniform(0.9, 1.1))
    return Scene(cup_position, cup_rotation, box_position, box_rotation, dropout)


DEFAULT_NOISE = 0.0005
"""Tracking noise of the bundled bags: metres of position; ten times that in radians of rotation."""


@dataclass(frozen=True, eq=False)
class Recording:
    """One recorded demonstration with its ground truth.

    Attributes
    ----------
    scene : Scene
    duration : float, seconds of movement (``DURATION`` unless stretched)
    start_ns : int, stamp of the first tool sample
    tool_times : (T,) array, the tool's published stamps, seconds from its first
    tool_positions : (T, 3) array, the tool's true position in the world at those stamps
    camera_times : (n,) array, stamps of the camera's messages, seconds from the first tool sample
    cup_seen : (n,) bool array, the camera message at that stamp reports the cup
    streams : the transforms the bag holds (``workbench.io.bag_writing.TFStream``)
    """

    scene: Scene
    duration: float
    start_ns: int
    tool_times: np.ndarray
    tool_positions: np.ndarray
    camera_times: np.ndarray
    cup_seen: np.ndarray
    streams: tuple

    @property
    def dropout(self) -> tuple[float, float]:
        """Seconds (from the first tool sample) in which the camera does not report the cup."""
        scale = self.duration / DURATION
        return self.scene.dropout[0] * scale, self.scene.dropout[1] * scale


def _stamps(rng: np.random.Generator, start: float, stop: float, rate: float, jitter: float) -> np.ndarray:
    """Seconds ``start + k / rate`` up to ``stop``, each but the first moved by up to ``jitter``."""
    t = start + np.arange(int(np.floor((stop - start) * rate)) + 1) / rate
    t[1:] += rng.uniform(-jitter, jitter, len(t) - 1)
    return t


def _relative(position, rotation, parent_position, parent_rotation) -> tuple[np.ndarray, Rotation]:
    """Pose in the parent frame of a pose given in the world (both batched or single)."""
    inverse = parent_rotation.inv()
    return inverse.apply(np.asarray(position) - parent_position), inverse * rotation


def _noisy(rng, position, rotation, noise: float) -> tuple[np.ndarray, Rotation]:
    if noise == 0:
        return position, rotation
    n = len(position)
    return position + rng.normal(0.0, noise, (n, 3)), rotation * Rotation.from_rotvec(
        rng.normal(0.0, 10 * noise, (n, 3))
    )


def record(
    scene: Scene, rng: np.random.Generator, *, duration: float = DURATION, noise: float = 0.0,
    start_ns: int = START_NS,
) -> Recording:
    """Record ``scene``: the tool at ~100 Hz (base -> tool), the camera at ~30 Hz (camera -> cup,
    camera -> box, the cup missing in the dropout), the static links once on ``/tf_static``.

    ``noise`` (metres; ten times it in radians) perturbs the tracked object poses only.
    """
    from workbench.io.bag_writing import TFStream

    def ns(t: np.ndarray) -> np.ndarray:
        return start_ns + np.round(np.asarray(t) * 1e9).astype(np.int64)

    tool_ns = ns(_stamps(rng, 0.0, duration, TOOL_RATE, 1e-3))
    tool_times = (tool_ns - tool_ns[0]) / 1e9
    tool_positions = scene.tool_position(tool_times, duration)
    camera_ns = ns(_stamps(rng, rng.uniform(-0.1, -0.1 + 1 / CAMERA_RATE), duration + 0.1, CAMERA_RATE, 2e-3))
    camera_times = (camera_ns - tool_ns[0]) / 1e9
    scale = duration / DURATION
    cup_seen = (camera_times < scene.dropout[0] * scale) | (camera_times > scene.dropout[1] * scale)
    T = len(tool_times)
    p, r = _relative(tool_positions, Rotation.from_quat(np.tile(TOOL_ROTATION.as_quat(), (T, 1))),
                     BASE_POSITION, BASE_ROTATION)
    at = ns([-0.2])
    streams = [
        TFStream("/tf_static", WORLD, CAMERA, at, CAMERA_POSITION[None], CAMERA_ROTATION.as_quat()[None]),
        TFStream("/tf_static", WORLD, BASE, at, BASE_POSITION[None], BASE_ROTATION.as_quat()[None]),
        TFStream("/tf", BASE, TOOL, tool_ns, p, r.as_quat()),
    ]
    for name, stamps in ((CUP, camera_ns[cup_seen]), (BOX, camera_ns)):
        position, rotation = scene.pose(name)
        n = len(stamps)
        p, r = _relative(np.tile(position, (n, 1)), Rotation.from_quat(np.tile(rotation.as_quat(), (n, 1))),
                         CAMERA_POSITION, CAMERA_ROTATION)
        p, r = _noisy(rng, p, r, noise)
        streams.append(TFStream("/tf", CAMERA, name, stamps, p, r.as_quat()))
    return Recording(scene, float(duration), int(tool_ns[0]), tool_times, tool_positions, camera_times,
                     cup_seen, tuple(streams))


def generate(n: int = 6, seed: int = 0, *, duration: float = DURATION, noise: float = 0.0) -> list[Recording]:
    """``n`` seeded scenes, each recorded (the bags start a minute apart)."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"pick-place: the number of demonstrations must be a positive integer, got {n!r}")
    if not np.isfinite(duration) or duration <= 0.5:
        raise ValueError(f"pick-place: duration must be more than 0.5 s, got {duration!r}")
    rng = np.random.default_rng(seed)
    return [
        record(sample_scene(rng), rng, duration=duration, noise=noise, start_ns=START_NS + m * 60 * 10**9)
        for m in range(n)
    ]


def bag_name(m: int, fmt: str) -> str:
    """File (``.bag``, ROS 1) or folder name of demonstration ``m``."""
    return f"pick_place_{m:02d}" + (".bag" if fmt == "ros1" else "")


def write_recordings(
    directory: str | Path, recordings: Sequence[Recording], fmt: str = "ros2-sqlite3"
) -> list[Path]:
    """Write each recording as a bag in ``directory`` (created if needed); returns their paths."""
    from workbench.io.bag_writing import write_tf_bag

    directory = Path(directory)
    paths = [directory / bag_name(m, fmt) for m in range(len(recordings))]
    existing = [p.name for p in paths if p.exists()]
    if existing:
        raise ValueError(f"{directory}: {', '.join(existing)} exist already; choose an empty folder")
    directory.mkdir(parents=True, exist_ok=True)
    return [write_tf_bag(path, rec.streams, fmt) for path, rec in zip(paths, recordings, strict=True)]


def ground_truth_demoset(
    recordings: Sequence[Recording], frames: Sequence[str] = FRAMES, rate: float | None = None
) -> DemoSet:
    """The demonstrations built from the ground truth, not from the bags: the true tool path at
    its stamps (or every ``1 / rate`` s from the first), the true frames, the cup unobserved
    inside the camera's dropout."""
    demos, poses = [], []
    for m, rec in enumerate(recordings):
        A, b = frame_matrices(rec.scene, frames)
        if rate is None:
            t, path = rec.tool_times, rec.tool_positions
        else:
            t = np.arange(int(np.floor(rec.tool_times[-1] * rate + 1e-9)) + 1) / rate
            path = rec.scene.tool_position(t, rec.duration)
        start, stop = rec.dropout
        available = np.ones((len(t), len(frames)), dtype=bool)
        if CUP in frames:
            available[:, list(frames).index(CUP)] = (t < start) | (t > stop)
        data = np.column_stack([t, path])
        demos.append(Demonstration(data, A, b, available, name=f"ground truth {m}"))
        poses.append({
            name: (*map(float, rec.scene.pose(name)[0]),
                   *map(float, rec.scene.pose(name)[1].as_quat(canonical=True, scalar_first=True)))
            for name in frames
        })
    return DemoSet(demos, frame_names=tuple(frames), output_names=("x", "y", "z"),
                   output_units=("m", "m", "m"), poses=poses, meta={"task": "pick_place_3d"})
