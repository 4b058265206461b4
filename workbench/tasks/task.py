"""The task description: everything task-specific that the Session, the view, the recorder and the
CLI read, instead of a task module's constants.

A task is a set of planar frames acting on the outputs ``[x, y, (z), (heading)]`` of a data point
``xi = [t, outputs...]``. A frame at pose ``(x, y, yaw)`` is

    A = G(yaw) @ S_j,        b = c_j + x e_x + y e_y + yaw e_heading,

where ``G(yaw)`` rotates the ``(x, y)`` rows by ``yaw`` (identity elsewhere), ``S_j`` is the frame's
fixed *shape* (a scale or a reflection of its ``(x, y)`` block, the other blocks of its ``A``) and
``c_j`` its fixed *offset* (height, heading offset). The dust task has ``S_j = I`` and
``c_j = [0, 0, 0, TABLE_HEIGHT, 0]``; a task inferred from data (:func:`infer_planar_task`) reads
``S_j`` and ``c_j`` from the first demonstration, so a scale or reflection in the data (pbdlib's
Data02) is kept when the user moves the frame. The yaw of a frame is the direction of its x axis,
the first column of the ``(x, y)`` block of ``A``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from workbench.model.data import MAX_CONDITION, TaskParameters
from workbench.tasks.angles import TWO_PI, nearest_angle_branch, wrap_angle
from workbench.tasks.glyph import NAMED_GLYPHS, Glyph
from workbench.tasks.kept_frames import availability, frame_key, kept_frame

__all__ = ["GLYPHS", "FrameSpec", "Glyph", "Task", "nearest_angle_branch", "wrap_angle"]

GLYPHS = tuple(NAMED_GLYPHS)
"""Names a frame's glyph may be given by (:data:`workbench.tasks.glyph.NAMED_GLYPHS`)."""
MAX_STEPS = 100_000
"""The most reproduction steps a task may ask for (a 100 Hz recording of over 16 minutes)."""
DEFAULT_N_COMPONENTS = 3
"""K of a task that gives none (pbdlib's demo_TPGMR01 uses 3); a task module sets its own."""
MAX_COORDINATE = 1e6
"""The largest magnitude of a workspace bound, a time, a height or a default pose coordinate."""


def named_glyph(glyph: Glyph | str, what: str) -> Glyph:
    """``glyph`` itself, or the glyph of :data:`GLYPHS` it names; ``ValueError`` naming ``what``."""
    if isinstance(glyph, str):
        if glyph not in NAMED_GLYPHS:
            raise ValueError(f"{what} must be a Glyph or one of {GLYPHS}, got {glyph!r}")
        return NAMED_GLYPHS[glyph]
    if not isinstance(glyph, Glyph):
        raise ValueError(f"{what} must be a Glyph, got {type(glyph).__name__}")
    return glyph


def _invertible(shape: np.ndarray) -> bool:
    """Whether a frame shape ``(d, d)`` is finite with a condition number of at most
    ``MAX_CONDITION`` (a rotation times it has the same condition number)."""
    return bool(np.all(np.isfinite(shape)) and np.linalg.cond(shape) <= MAX_CONDITION)


@dataclass(frozen=True)
class FrameSpec:
    """One task frame.

    Attributes
    ----------
    name : str
    color : (3,) tuple of int, 0-255 RGB
    movable : bool
        False for a fixed frame that is always observed (the dust task's robot base).
    glyph : Glyph
        How the frame is drawn (:class:`workbench.tasks.glyph.Glyph`); a name of :data:`GLYPHS`
        is taken as that named glyph.
    symmetry_period : float
        The frame's rotational symmetry (rad): ``2 pi``, or ``pi`` for an ellipse.
    shape : (d, d) nested tuple or None
        ``S_j``; None is the identity.
    offset : (d,) tuple or None
        ``c_j``; None is zero.
    """

    name: str
    color: tuple[int, int, int]
    movable: bool = True
    glyph: Glyph | str = "frame"
    symmetry_period: float = TWO_PI
    shape: tuple[tuple[float, ...], ...] | None = None
    offset: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "glyph", named_glyph(self.glyph, f"frame {self.name!r}: glyph"))
        if len(self.color) != 3 or not all(0 <= int(c) <= 255 for c in self.color):
            raise ValueError(f"frame {self.name!r}: color must be three integers 0-255, got {self.color}")
        if not (self.symmetry_period > 0 and math.isfinite(self.symmetry_period)):
            raise ValueError(f"frame {self.name!r}: symmetry_period must be positive")


@dataclass(frozen=True)
class Task:
    """A task description (see the module docstring for the pose-to-frame map).

    Attributes
    ----------
    kind : str
        ``"dust"`` (the paper's experiment) or ``"planar"`` (inferred from data).
    frames : tuple of FrameSpec, ``P`` of them, in the data's frame order
    output_names, output_units : (D,) tuples of str
    position_dims : tuple of int
        Output indices of ``x, y`` (and ``z``): ``(0, 1, 2)`` for the dust task.
    heading_dim : int or None
        Output index of a heading shifted by the frame's yaw (the broom angle), if any.
    workspace : ((x0, x1), (y0, y1))
        Where frames may be placed and demonstrations drawn.
    surface_height : float
        Height of the frames (the table) in the scene; 0 for 2-D outputs.
    has_table : bool
        Draw a table (dust) or only the workspace rectangle.
    time_range : (t_start, t_end)
    n_steps : int
        Steps of a reproduction over ``time_range``.
    default_poses : dict name -> (x, y, yaw)
    tool : Glyph
        How the tool (the reproduced output) is drawn: parts at the tool's point, turned by its
        heading, and its first axis the heading tick (drawn when the task has a heading); a name
        of :data:`GLYPHS` (``"broom"``, ``"marker"``) is taken as that named glyph.
    default_n_components : int
    name : str
        A human-readable title.
    focus_frame : str
        The movable frame a view shows first (the Frames panel opens it); "" is the first.
    """

    kind: str
    frames: tuple[FrameSpec, ...]
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    position_dims: tuple[int, ...]
    heading_dim: int | None
    workspace: tuple[tuple[float, float], tuple[float, float]]
    surface_height: float
    has_table: bool
    time_range: tuple[float, float]
    n_steps: int
    default_poses: Mapping[str, tuple[float, float, float]]
    tool: Glyph | str = "marker"
    default_n_components: int = DEFAULT_N_COMPONENTS
    name: str = ""
    focus_frame: str = ""
    _index: dict[str, int] = field(default_factory=dict, init=False, repr=False, compare=False)
    _frame_cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = [f.name for f in self.frames]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"task: frames need distinct names, got {names}")
        dim = self.dim
        if len(self.output_units) != dim - 1:
            raise ValueError(f"task: {dim - 1} outputs need as many units, got {list(self.output_units)}")
        if len(self.position_dims) not in (2, 3) or not all(0 <= i < dim - 1 for i in self.position_dims):
            raise ValueError(f"task: position_dims must be 2 or 3 output indices, got {self.position_dims}")
        if self.heading_dim is not None and not 0 <= self.heading_dim < dim - 1:
            raise ValueError(f"task: heading_dim {self.heading_dim} is not an output index")
        object.__setattr__(self, "tool", named_glyph(self.tool, "task: tool"))
        self._check_sizes()
        if self.focus_frame and self.focus_frame not in [f.name for f in self.frames if f.movable]:
            raise ValueError(f"task: focus_frame {self.focus_frame!r} is not one of the movable frames")
        (x0, x1), (y0, y1) = self.workspace
        t0, t1 = self.time_range
        if not (x0 < x1 and y0 < y1 and t0 < t1 and self.n_steps >= 2):
            raise ValueError(
                f"task: need x0 < x1, y0 < y1, t_start < t_end and n_steps >= 2, got workspace "
                f"{self.workspace}, time_range {self.time_range}, n_steps {self.n_steps}"
            )
        missing = sorted(set(names) - set(self.default_poses))
        if missing:
            raise ValueError(f"task: no default pose for frame(s) {missing}")
        for spec in self.frames:
            if spec.shape is not None and np.shape(spec.shape) != (dim, dim):
                raise ValueError(f"task: shape of frame {spec.name!r} must be ({dim}, {dim})")
            if spec.shape is not None and not _invertible(np.asarray(spec.shape, dtype=float)):
                raise ValueError(
                    f"task: shape of frame {spec.name!r} must be finite and invertible (condition "
                    f"number at most {MAX_CONDITION:.0e}), e.g. a scale or a reflection"
                )
            if spec.offset is not None and np.shape(spec.offset) != (dim,):
                raise ValueError(f"task: offset of frame {spec.name!r} must be ({dim},)")
        object.__setattr__(
            self, "default_poses", {n: tuple(map(float, p)) for n, p in self.default_poses.items()}
        )
        self._index.update({name: j for j, name in enumerate(names)})

    def _check_sizes(self) -> None:
        """Refuse a description no view could draw: non-finite or huge numbers, too many steps
        (a hostile sidecar must end in one line, not in an allocation of gigabytes)."""
        if not isinstance(self.n_steps, int | np.integer) or not 2 <= self.n_steps <= MAX_STEPS:
            raise ValueError(
                f"task: n_steps must be a whole number from 2 to {MAX_STEPS}, got {self.n_steps!r}"
            )
        numbers = {
            "workspace": np.asarray(self.workspace, dtype=float),
            "time_range": np.asarray(self.time_range, dtype=float),
            "surface_height": np.asarray(self.surface_height, dtype=float),
            **{f"default pose of {n!r}": np.asarray(p, dtype=float) for n, p in self.default_poses.items()},
        }
        for name, values in numbers.items():
            if not np.all(np.abs(values) <= MAX_COORDINATE):  # False for NaN too
                raise ValueError(f"task: {name} must be finite numbers of magnitude at most "
                                 f"{MAX_COORDINATE:.0e}, got {values.tolist()}")

    # -- names and axes ------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        """``d = 1 + D``, the dimension of a data point (time first)."""
        return 1 + len(self.output_names)

    @functools.cached_property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.frames)

    @functools.cached_property
    def movable_frames(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.frames if f.movable)

    @functools.cached_property
    def fixed_frames(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.frames if not f.movable)

    def __getstate__(self) -> dict:
        """Pickled without the kept frame transforms (:mod:`workbench.tasks.kept_frames`)."""
        return {**self.__dict__, "_frame_cache": {}}

    @property
    def colors(self) -> dict[str, tuple[int, int, int]]:
        return {f.name: tuple(int(c) for c in f.color) for f in self.frames}

    @property
    def duration(self) -> float:
        return float(self.time_range[1] - self.time_range[0])

    def frame(self, name: str) -> FrameSpec:
        """The :class:`FrameSpec` of ``name`` (``ValueError`` naming the frames if unknown)."""
        if name not in self._index:
            raise ValueError(f"unknown frame {name!r}; the frames are {list(self.frame_names)}")
        return self.frames[self._index[name]]

    def times(self) -> np.ndarray:
        """The reproduction time grid, ``(n_steps,)``."""
        return np.linspace(self.time_range[0], self.time_range[1], self.n_steps)

    def position(self, outputs: np.ndarray) -> np.ndarray:
        """Scene positions of outputs ``(..., D)``: ``(..., 3)``, ``z = surface_height`` when 2-D."""
        outputs = np.asarray(outputs, dtype=float)
        xyz = np.full(outputs.shape[:-1] + (3,), float(self.surface_height))
        xyz[..., : len(self.position_dims)] = outputs[..., list(self.position_dims)]
        return xyz

    def heading(self, outputs: np.ndarray) -> np.ndarray | None:
        """The heading of outputs ``(..., D)``, ``(...,)``, or None when the task has none."""
        if self.heading_dim is None:
            return None
        return np.asarray(outputs, dtype=float)[..., self.heading_dim]

    def in_workspace(self, x: float, y: float) -> bool:
        (x0, x1), (y0, y1) = self.workspace
        return bool(x0 <= x <= x1 and y0 <= y <= y1)

    # -- poses as the user moves them ------------------------------------------------------------
    @property
    def pose_coordinates(self) -> tuple[str, ...]:
        """The coordinates a frame is moved along (``Session.move_frame``'s keywords)."""
        return ("x", "y", "yaw")

    def canonical_pose(self, pose: Sequence[float]) -> tuple[float, ...]:
        """``pose`` as the Session keeps it: ``(x, y, yaw)`` with yaw in ``[-pi, pi)``."""
        x, y, yaw = (float(v) for v in pose)
        return (x, y, wrap_angle(yaw))

    def moved_pose(self, name: str, pose: Sequence[float], changes: Mapping[str, float]) -> tuple[float, ...]:
        """``pose`` of frame ``name`` with the coordinates in ``changes`` replaced (the others kept).

        ``ValueError`` for a coordinate the task's frames do not have (a planar frame has no ``z``,
        ``roll`` or ``pitch``) and for a position outside the workspace.
        """
        self._check_coordinates(name, changes)
        x, y, yaw = pose
        moved = (
            float(changes.get("x", x)), float(changes.get("y", y)),
            wrap_angle(float(changes["yaw"])) if "yaw" in changes else float(yaw),
        )
        self.check_reachable(name, moved[0], moved[1])
        return moved

    def move_arguments(self, pose: Sequence[float]) -> dict[str, float]:
        """The ``move_frame`` keywords that put a frame at ``pose`` exactly (its event's args)."""
        x, y, yaw = pose
        return {"x": float(x), "y": float(y), "yaw": float(yaw)}

    def _check_coordinates(self, name: str, changes: Mapping[str, float]) -> None:
        if not changes:
            raise ValueError(f"move_frame({name!r}) needs at least one of {', '.join(self.pose_coordinates)}")
        unknown = [c for c in changes if c not in self.pose_coordinates]
        if unknown:
            raise ValueError(
                f"frame {name!r} of this planar task moves along {', '.join(self.pose_coordinates)} only, "
                f"not {', '.join(unknown)}; 3D moves need a task with 3D frames (a set whose frames "
                "are 3D rotations, e.g. one imported from a ROS bag)"
            )

    def check_reachable(self, name: str, x: float, y: float) -> None:
        """``ValueError`` unless ``(x, y)`` lies in the workspace, saying where it may be."""
        if not self.in_workspace(x, y):
            (x_min, x_max), (y_min, y_max) = self.workspace
            where = "off the table" if self.has_table else "outside the workspace"
            unit = self.output_units[self.position_dims[0]]
            unit = f" {unit}" if unit else ""
            raise ValueError(
                f"pose ({x:.3f}, {y:.3f}) of {name!r} is {where}; "
                f"x must be in [{x_min:g}, {x_max:g}]{unit} and y in [{y_min:g}, {y_max:g}]{unit}"
            )

    # -- poses and frames ----------------------------------------------------------------------
    def frame_transform(self, name: str, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """``(A (d, d), b (d,))`` of frame ``name`` at ``pose = (x, y, yaw)``."""
        spec = self.frame(name)
        x, y, yaw = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise ValueError(f"pose of {name!r} must be finite, got {(x, y, yaw)}")
        d = self.dim
        ix, iy = 1 + self.position_dims[0], 1 + self.position_dims[1]
        rotation = np.eye(d)
        c, s = math.cos(yaw), math.sin(yaw)
        rotation[ix, ix], rotation[ix, iy], rotation[iy, ix], rotation[iy, iy] = c, -s, s, c
        A = rotation if spec.shape is None else rotation @ np.asarray(spec.shape, dtype=float)
        b = np.zeros(d) if spec.offset is None else np.array(spec.offset, dtype=float)
        b[ix] += x
        b[iy] += y
        if self.heading_dim is not None:
            b[1 + self.heading_dim] += yaw
        return A, b

    def poses_of(self, A: np.ndarray, b: np.ndarray) -> dict[str, tuple[float, float, float]]:
        """Read the poses ``{name: (x, y, yaw)}`` back from frames ``A (P, d, d)``, ``b (P, d)``."""
        A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
        ix, iy = 1 + self.position_dims[0], 1 + self.position_dims[1]
        poses = {}
        for j, name in enumerate(self.frame_names):
            yaw = math.atan2(A[j, iy, ix], A[j, ix, ix])
            x, y = b[j, ix], b[j, iy]
            spec = self.frames[j]
            if spec.offset is not None:
                x, y = x - spec.offset[ix], y - spec.offset[iy]
            poses[name] = (float(x), float(y), float(yaw))
        return poses

    def task_parameters(
        self,
        poses: Mapping[str, Sequence[float]],
        t: np.ndarray,
        available: Mapping[str, bool | np.ndarray] | np.ndarray | None = None,
        reference_yaws: Mapping[str, float] | None = None,
    ) -> TaskParameters:
        """Task parameters for given frame poses and availability.

        Parameters
        ----------
        poses : mapping name -> (x, y, yaw)
            Poses of the movable frames (a fixed frame may be given only at its default pose). A
            frame that is never observed may be left out (its default pose is used).
        t : (T,) array
            Times of the reproduction (only the number of steps is used: the frames are constant).
        available : mapping name -> bool or (T,) bool array, or (T, P) bool array, optional
            Where each frame is observed; missing names are observed throughout (an array: every
            frame, in the task's frame order). Fixed frames are always observed.
        reference_yaws : mapping name -> float, optional
            Yaw around which each frame's angle is expressed (e.g. the mean training yaw); a yaw is
            replaced by its branch nearest the reference (modulo the frame's symmetry period) so
            that a frame turned past +-180 degrees does not make a heading output spin a full turn.
            Default: the default poses' yaws.

        Returns
        -------
        TaskParameters with ``A (T, P, d, d)``, ``b (T, P, d)``, ``available (T, P)``.
        """
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or len(t) < 1:
            raise ValueError(
                f"task parameters: t must be a non-empty 1-D array of times, got shape {t.shape}"
            )
        n_steps = len(t)
        available = {} if available is None else available
        for mapping, what in (
            (poses, "poses"),
            (available if isinstance(available, Mapping) else {}, "available"),
            (reference_yaws or {}, "reference_yaws"),
        ):
            unknown = sorted(set(mapping) - set(self.frame_names))
            if unknown:
                raise ValueError(
                    f"task parameters: {what}: unknown frame(s) {unknown}; "
                    f"the frames are {list(self.frame_names)}"
                )
        avail = availability(available, n_steps, self._index, self.fixed_frames)
        A, b = self._frames_at(poses, avail, reference_yaws)
        # each A is a rotation times the frame's shape, whose condition number __post_init__ bounded
        return TaskParameters._of_invertible_frames(A, b, avail, n_steps)

    def _frames_at(
        self, poses: Mapping, avail: np.ndarray, reference_yaws: Mapping[str, float] | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``A (P, d, d)``, ``b (P, d)`` of every frame at ``poses`` (checked; the default pose
        of a frame left out), each yaw on its branch nearest the reference."""
        reference = {name: self.default_poses[name][2] for name in self.frame_names}
        for name, value in (reference_yaws or {}).items():
            if not math.isfinite(float(value)):
                raise ValueError(f"task parameters: reference yaw of {name!r} is not finite")
            reference[name] = float(value)
        P, d = len(self.frames), self.dim
        A, b = np.empty((P, d, d)), np.empty((P, d))
        cache = self._frame_cache
        for j, spec in enumerate(self.frames):
            key = frame_key(spec.name, poses, reference[spec.name])
            frame = None if key is None else cache.get(key)
            if frame is None:
                pose = self._pose_of(spec, poses, avail[:, j])
                branch = nearest_angle_branch(pose[2], reference[spec.name], spec.symmetry_period)
                frame = kept_frame(cache, key, self.frame_transform(spec.name, (pose[0], pose[1], branch)))
            A[j], b[j] = frame
        return A, b

    def _missing_pose(self, spec: FrameSpec, poses: Mapping, observed: np.ndarray, coordinates: str):
        """The default pose of frame ``spec`` when ``poses`` leaves it out, else None;
        ``ValueError`` if it is left out although movable and ``observed`` (T,) somewhere."""
        if spec.name in poses:
            return None
        if spec.movable and observed.any():
            raise ValueError(
                f"task parameters: no pose given for {spec.name!r}, which is observed; "
                f"give its {coordinates} or mark it unavailable"
            )
        return self.default_poses[spec.name]

    def _pose_of(self, spec: FrameSpec, poses: Mapping, observed: np.ndarray) -> tuple[float, float, float]:
        default = self.default_poses[spec.name]
        missing = self._missing_pose(spec, poses, observed, "(x, y, yaw)")
        if missing is not None:
            return missing
        value = poses[spec.name]
        try:
            x, y, yaw = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(
                f"pose of {spec.name!r} must be three numbers (x, y, yaw), got {value!r}"
            ) from None
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise ValueError(f"pose of {spec.name!r} must be finite, got {(x, y, yaw)}")
        if not spec.movable and not all(  # np.allclose's test, on three numbers
            abs(v - v0) <= 1e-9 + 1e-5 * abs(v0) for v, v0 in zip((x, y, yaw), default, strict=True)
        ):
            raise ValueError(f"task parameters: the {spec.name} frame is fixed at {default}, got {value}")
        return x, y, yaw

    # -- files ---------------------------------------------------------------------------------
    def to_json(self) -> dict:
        """A JSON-serialisable description (the dataset sidecar's ``"task"``), see
        :func:`workbench.tasks.task_json.task_to_json`."""
        from workbench.tasks.task_json import task_to_json

        return task_to_json(self)

    @classmethod
    def from_json(cls, value: Mapping) -> Task:
        """Inverse of :meth:`to_json` (a planar or a spatial task, by its ``"kind"``); ``ValueError``
        saying which field is wrong."""
        from workbench.tasks.task_json import task_from_json

        return task_from_json(value)
