"""Spatial tasks: frames whose pose is a 3D position and a rotation (SE(3)), as a tracker reports them.

A pose is ``(x, y, z, qw, qx, qy, qz)``: the frame's origin and its orientation as a unit
quaternion, scalar first, kept with ``qw >= 0``. On data ``xi = [t, outputs...]`` whose outputs
``position_dims`` (``(0, 1, 2)`` when inferred) are the position ``(x, y, z)``, a frame at that
pose is

    A = blockdiag(1, R) (identity on any further output),   b = (0, p) (zero on any further output),

with ``R`` the quaternion's rotation matrix placed on the position rows and columns and ``p`` the
position: a point seen from the frame is its position in the frame's axes, time left alone.

For typing, a rotation is also given as ``roll, pitch, yaw`` (radians): scipy's extrinsic ``"xyz"``
Euler angles, ``R = R_z(yaw) R_y(pitch) R_x(roll)`` (ROS's RPY), so a frame turned only about the
vertical has the yaw a planar task would give it. :func:`infer_spatial_task` reads such a task
from a demonstration set whose frames are rotations (the ROS bag importer's sets).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.tasks.demoset import DemoSet
from workbench.tasks.kept_frames import frame_key, kept_frame
from workbench.tasks.planar import INFERRED_N_COMPONENTS, PALETTE, WORKSPACE_MARGIN, observed_frame
from workbench.tasks.task import FrameSpec, Task

__all__ = [
    "EULER",
    "SPATIAL_KIND",
    "SpatialTask",
    "infer_spatial_task",
    "pose_from_rpy",
    "quaternion_of",
    "rotation_of",
    "rpy_of",
    "spatial_frame",
]

SPATIAL_KIND = "spatial"
EULER = "xyz"
"""scipy's extrinsic x-y-z Euler sequence: ``R = R_z(yaw) R_y(pitch) R_x(roll)``."""
ROTATION_TOL = 1e-6
"""How far ``R^T R`` may be from the identity (and ``det R`` from 1) for a frame to be a rotation."""


def _unit(quaternion: Sequence[float], what: str) -> np.ndarray:
    """``(qw, qx, qy, qz)`` of norm 1 with ``qw >= 0`` (left bit for bit when it already is one)."""
    q = np.array([float(v) for v in quaternion], dtype=float)
    norm = float(np.linalg.norm(q)) if q.shape == (4,) else 0.0
    if q.shape != (4,) or not np.all(np.isfinite(q)) or norm < 1e-9:
        raise ValueError(
            f"{what}: a rotation is a quaternion (qw, qx, qy, qz) of non-zero norm, got {quaternion!r}"
        )
    if abs(norm - 1.0) > 1e-12:
        q = q / norm
    return -q if q[0] < 0 else q


def quaternion_of(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """``(qw, qx, qy, qz)``, ``qw >= 0``, of a rotation matrix ``(3, 3)``."""
    q = Rotation.from_matrix(np.asarray(rotation, dtype=float)).as_quat(scalar_first=True)
    return tuple(float(v) for v in (-q if q[0] < 0 else q))


def rotation_of(quaternion: Sequence[float]) -> np.ndarray:
    """The rotation matrix ``(3, 3)`` of ``(qw, qx, qy, qz)`` (normalised)."""
    return Rotation.from_quat(_unit(quaternion, "rotation"), scalar_first=True).as_matrix()


def rpy_of(pose: Sequence[float]) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` (rad, :data:`EULER`) of a pose ``(x, y, z, qw, qx, qy, qz)``.

    At ``pitch = +-pi/2`` (gimbal lock) roll and yaw are not separable; scipy then returns a roll of 0.
    """
    rotation = Rotation.from_quat(_unit(pose[3:7], "pose"), scalar_first=True)
    return tuple(float(v) for v in rotation.as_euler(EULER))


def pose_from_rpy(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """``(x, y, z, qw, qx, qy, qz)`` of a position and roll, pitch, yaw (rad, :data:`EULER`)."""
    q = Rotation.from_euler(EULER, [roll, pitch, yaw]).as_quat(scalar_first=True)
    q = -q if q[0] < 0 else q
    return (float(x), float(y), float(z), *(float(v) for v in q))


def spatial_frame(
    pose: Sequence[float], dim: int, position_dims: Sequence[int] = (0, 1, 2)
) -> tuple[np.ndarray, np.ndarray]:
    """``A (dim, dim)``, ``b (dim,)`` of a frame at ``pose = (x, y, z, qw, qx, qy, qz)``: the
    rotation on the rows and columns ``1 + position_dims``, the identity (and ``b = 0``) elsewhere."""
    rows = [1 + int(i) for i in position_dims]
    A, b = np.eye(dim), np.zeros(dim)
    A[np.ix_(rows, rows)] = rotation_of(pose[3:7])
    b[rows] = [float(v) for v in pose[:3]]
    return A, b


@dataclass(frozen=True)
class SpatialTask(Task):
    """A task whose frames are SE(3) poses (see the module docstring); ``kind == "spatial"``.

    Attributes (besides :class:`~workbench.tasks.task.Task`'s)
    ----------
    height_range : (z0, z1)
        Where a frame's ``z`` may be (``workspace`` bounds ``x`` and ``y``).

    ``default_poses`` are ``(x, y, z, qw, qx, qy, qz)``; ``heading_dim`` is None, ``position_dims``
    three outputs, and the frames have no ``shape`` or ``offset``.
    """

    height_range: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        if self.kind != SPATIAL_KIND or self.heading_dim is not None or len(self.position_dims) != 3:
            raise ValueError(
                f"spatial task: needs kind {SPATIAL_KIND!r}, no heading_dim and 3 position_dims, got "
                f"{self.kind!r}, {self.heading_dim}, {self.position_dims}"
            )
        for spec in self.frames:
            if spec.shape is not None or spec.offset is not None:
                raise ValueError(f"spatial task: frame {spec.name!r} cannot have a shape or an offset")
        z0, z1 = (float(v) for v in self.height_range)
        if not (math.isfinite(z0) and math.isfinite(z1) and z0 < z1):
            raise ValueError(f"spatial task: height_range must be z0 < z1, got {self.height_range}")
        object.__setattr__(self, "height_range", (z0, z1))
        poses = {}
        for name, pose in self.default_poses.items():
            poses[name] = self._checked(name, pose)
        object.__setattr__(self, "default_poses", poses)
        super().__post_init__()

    def _checked(self, name: str, pose: Sequence[float]) -> tuple[float, ...]:
        try:
            values = [float(v) for v in pose]
        except (TypeError, ValueError):
            values = []
        if len(values) != 7 or not all(math.isfinite(v) for v in values):
            raise ValueError(
                f"pose of {name!r} must be 7 finite numbers (x, y, z, qw, qx, qy, qz), got {pose!r}"
            )
        return (*values[:3], *(float(v) for v in _unit(values[3:], f"pose of {name!r}")))

    # -- poses as the user moves them ------------------------------------------------------------
    @property
    def pose_coordinates(self) -> tuple[str, ...]:
        return ("x", "y", "z", "roll", "pitch", "yaw")

    def canonical_pose(self, pose: Sequence[float]) -> tuple[float, ...]:
        """``(x, y, z, qw, qx, qy, qz)`` with a unit quaternion, ``qw >= 0``."""
        return self._checked("frame", pose)

    def moved_pose(self, name: str, pose: Sequence[float], changes: Mapping[str, float]) -> tuple[float, ...]:
        """``pose`` with the given coordinates replaced: any of ``x, y, z`` (the others kept bit for
        bit) and any of ``roll, pitch, yaw`` (the other angles kept, read from the rotation), or a
        whole ``quaternion`` (not with angles)."""
        changes = dict(changes)
        quaternion = changes.pop("quaternion", None)
        if not changes and quaternion is None:
            raise ValueError(f"move_frame({name!r}) needs at least one of {', '.join(self.pose_coordinates)}")
        unknown = [c for c in changes if c not in self.pose_coordinates]
        if unknown:
            raise ValueError(f"frame {name!r} moves along {', '.join(self.pose_coordinates)}, not {unknown}")
        angles = [c for c in ("roll", "pitch", "yaw") if c in changes]
        if quaternion is not None and angles:
            raise ValueError(f"move_frame({name!r}): give either a quaternion or roll/pitch/yaw, not both")
        x, y, z = (float(changes.get(c, v)) for c, v in zip("xyz", pose[:3], strict=True))
        rotation = (
            tuple(pose[3:7]) if quaternion is None else tuple(_unit(quaternion, f"quaternion of {name!r}"))
        )
        if angles:
            rpy = dict(zip(("roll", "pitch", "yaw"), rpy_of(pose), strict=True))
            rpy.update({c: float(changes[c]) for c in angles})
            rotation = pose_from_rpy(0.0, 0.0, 0.0, rpy["roll"], rpy["pitch"], rpy["yaw"])[3:]
        self.check_reachable(name, x, y, z)
        return (x, y, z, *(float(v) for v in rotation))

    def move_arguments(self, pose: Sequence[float]) -> dict:
        x, y, z = (float(v) for v in pose[:3])
        return {"x": x, "y": y, "z": z, "quaternion": [float(v) for v in pose[3:7]]}

    def check_reachable(self, name: str, x: float, y: float, z: float | None = None) -> None:
        """``ValueError`` unless ``(x, y)`` is in the workspace and ``z`` in the height range."""
        super().check_reachable(name, x, y)
        z0, z1 = self.height_range
        if z is not None and not z0 <= z <= z1:
            raise ValueError(
                f"z = {z:.3f} of {name!r} is outside the workspace; z must be in [{z0:g}, {z1:g}]"
            )

    def rpy(self, pose: Sequence[float]) -> tuple[float, float, float]:
        """``(roll, pitch, yaw)`` of a pose (:func:`rpy_of`)."""
        return rpy_of(pose)

    # -- poses and frames ----------------------------------------------------------------------
    def frame_transform(self, name: str, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """``(A (d, d), b (d,))`` of frame ``name`` at ``pose = (x, y, z, qw, qx, qy, qz)``."""
        self.frame(name)
        return spatial_frame(self._checked(name, pose), self.dim, self.position_dims)

    def poses_of(self, A: np.ndarray, b: np.ndarray) -> dict[str, tuple[float, ...]]:
        """The poses ``{name: (x, y, z, qw, qx, qy, qz)}`` of frames ``A (P, d, d)``, ``b (P, d)``."""
        A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
        rows = [1 + i for i in self.position_dims]
        return {
            name: (*(float(v) for v in b[j, rows]), *quaternion_of(A[j][np.ix_(rows, rows)]))
            for j, name in enumerate(self.frame_names)
        }

    def _frames_at(
        self, poses: Mapping, avail: np.ndarray, reference_yaws=None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Like the planar task's, with 7-number poses (``reference_yaws`` does not apply)."""
        P, d = len(self.frames), self.dim
        A, b = np.empty((P, d, d)), np.empty((P, d))
        for j, spec in enumerate(self.frames):
            key = frame_key(spec.name, poses, 0.0)
            frame = None if key is None else self._frame_cache.get(key)
            if frame is None:
                frame = kept_frame(self._frame_cache, key, self._frame_of(spec, poses, avail[:, j]))
            A[j], b[j] = frame
        return A, b

    def _frame_of(self, spec, poses: Mapping, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The checked ``A (d, d)``, ``b (d,)`` of frame ``spec`` at its pose in ``poses``."""
        default = self.default_poses[spec.name]
        pose = self._missing_pose(spec, poses, observed, "(x, y, z, qw, qx, qy, qz)")
        if pose is None:
            pose = self._checked(spec.name, poses[spec.name])
            if not spec.movable and not np.allclose(pose, default):
                raise ValueError(f"task parameters: the {spec.name} frame is fixed at {default}")
        return spatial_frame(pose, self.dim, self.position_dims)


def _check_spatial(A: np.ndarray, b: np.ndarray, where: str) -> None:
    """``ValueError`` unless frames ``A (n, d, d)``, ``b (n, d)`` leave time alone, rotate the
    position (outputs 0-2) and leave any further output alone."""
    d = A.shape[-1]
    e0 = np.eye(d)[0]
    if not (
        np.allclose(A[:, 0], e0, atol=ROTATION_TOL)
        and np.allclose(A[:, :, 0], e0, atol=ROTATION_TOL)
        and np.allclose(b[:, 0], 0.0, atol=ROTATION_TOL)
    ):
        raise ValueError(f"{where} transforms time (A[0] must be e_0, A[:, 0] e_0 and b[0] 0)")
    R = A[:, 1:4, 1:4]
    if not (
        np.allclose(np.swapaxes(R, -1, -2) @ R, np.eye(3), atol=ROTATION_TOL)
        and np.allclose(np.linalg.det(R), 1.0, atol=ROTATION_TOL)
    ):
        raise ValueError(f"{where}: its (x, y, z) block is not a rotation (R^T R = I, det R = 1)")
    if d > 4 and not (
        np.allclose(A[:, 4:, 4:], np.eye(d - 4), atol=ROTATION_TOL)
        and np.allclose(A[:, 1:4, 4:], 0.0, atol=ROTATION_TOL)
        and np.allclose(A[:, 4:, 1:4], 0.0, atol=ROTATION_TOL)
        and np.allclose(b[:, 4:], 0.0, atol=ROTATION_TOL)
    ):
        raise ValueError(f"{where} changes the outputs after (x, y, z); a 3D frame leaves them alone")


def infer_spatial_task(demoset: DemoSet) -> SpatialTask:
    """The spatial task of a set whose frames rotate and translate the position ``(x, y, z)``.

    Parameters
    ----------
    demoset : DemoSet
        Outputs 0-2 are the position; any further output is left alone by every frame.

    Returns
    -------
    SpatialTask: every frame movable, default poses read at each frame's first observed step,
    the workspace and height range the extent of the demonstrations and frames plus a margin, the
    time range and steps the first demonstration's.

    Raises
    ------
    ValueError
        Naming the frame and demonstration whose frames are not 3D rotations and translations.
    """
    if demoset.dim < 4:
        raise ValueError(f"a 3D task needs 3 position outputs (x, y, z), the data has {demoset.dim - 1}")
    frames, poses = [], {}
    for name, j in zip(demoset.frame_names, range(demoset.n_frames), strict=True):
        A, b, _ = observed_frame(demoset, j, name, _check_spatial)
        frames.append(b[:, 1:4])
        poses[name] = (*(float(v) for v in b[0, 1:4]), *quaternion_of(A[0, 1:4, 1:4]))
    points = np.concatenate([demo.data[:, 1:4] for demo in demoset.demos] + frames)
    low, high = points.min(axis=0), points.max(axis=0)
    margin = WORKSPACE_MARGIN * max(float(np.max(high - low)), 1e-6)
    low, high = low - margin, high + margin
    t = demoset.demos[0].data[:, 0]
    return SpatialTask(
        kind=SPATIAL_KIND,
        name=str(demoset.meta.get("source", "3D task")),
        frames=tuple(
            FrameSpec(name=name, color=PALETTE[j % len(PALETTE)])
            for j, name in enumerate(demoset.frame_names)
        ),
        output_names=demoset.output_names,
        output_units=demoset.output_units,
        position_dims=(0, 1, 2),
        heading_dim=None,
        workspace=((float(low[0]), float(high[0])), (float(low[1]), float(high[1]))),
        surface_height=float(low[2]),
        has_table=False,
        time_range=(float(t[0]), float(t[-1])),
        n_steps=int(len(t)),
        default_poses=poses,
        tool="marker",
        default_n_components=INFERRED_N_COMPONENTS,
        height_range=(float(low[2]), float(high[2])),
    )
