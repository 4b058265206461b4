"""The dust-sweeping task of the paper, simulated: frames, task parameters and a seeded demonstrator.

A data point is ``xi = [t, x, y, z, angle]`` (``d = 5``): time in seconds, the broom's position in
metres (robot base at the origin, z up) and its angle about the vertical axis in radians. Four frames,
in this order: ``robot`` (``A = I``, ``b = 0``, always observed), ``dust_pan``, ``dust_1``, ``dust_2``.
A planar pose ``(x, y, yaw)`` on the table gives ``A = blockdiag(1, R_z(yaw), 1)`` and
``b = [0, x, y, TABLE_HEIGHT, yaw]``, so a point seen from a target frame is its position in the
target's axes, its height above the table and the broom angle relative to the target's principal axis.

The demonstrator moves the broom from nearly the same rest pose near the robot to dust 1, dust 2 and
into the pan. At each target it comes down on the table oriented along the target's principal axis
and makes a short stroke along that axis; between targets it is lifted. Segments are minimum-jerk,
the phase durations vary by a few percent per demonstration and small smooth noise is added, so that
the motion seen from each target frame is consistent across demonstrations around that target's phase.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from workbench.model.data import Demonstration, TaskParameters
from workbench.tasks.demoset import DemoSet
from workbench.tasks.motion import smooth_noise, submovements
from workbench.tasks.task import FrameSpec, Task, nearest_angle_branch  # noqa: F401 (re-exported)

FRAME_NAMES: tuple[str, ...] = ("robot", "dust_pan", "dust_1", "dust_2")
TARGET_NAMES: tuple[str, ...] = ("dust_1", "dust_2", "dust_pan")  # in the order they are visited
OUTPUT_NAMES: tuple[str, ...] = ("x", "y", "z", "angle")
OUTPUT_UNITS: tuple[str, ...] = ("m", "m", "m", "rad")
FRAME_COLORS: dict[str, tuple[int, int, int]] = {
    "robot": (0, 0, 0),
    "dust_pan": (0, 0, 255),
    "dust_1": (255, 0, 0),
    "dust_2": (0, 160, 0),
}
TABLE_X: tuple[float, float] = (0.15, 1.0)  # metres, robot base at the origin
TABLE_Y: tuple[float, float] = (-0.6, 0.6)
TABLE_HEIGHT: float = 0.0
DURATION: float = 10.0
N_STEPS: int = 200
DIM: int = 1 + len(OUTPUT_NAMES)

# Broom rest pose near the robot (x, y, z, angle), and heights above the table.
START_POSE: tuple[float, float, float, float] = (0.25, 0.0, TABLE_HEIGHT + 0.15, 0.0)
CONTACT_HEIGHT: float = 0.02  # broom head on the table (tracked point above the bristles)
LIFT_HEIGHT: float = 0.12  # while travelling between targets

# Nominal target poses (x, y, yaw) and how far a demonstration's poses are randomised around them.
NOMINAL_POSES: dict[str, tuple[float, float, float]] = {
    "robot": (0.0, 0.0, 0.0),
    "dust_pan": (0.45, -0.38, -np.pi / 2),
    "dust_1": (0.55, 0.25, 0.4),
    "dust_2": (0.78, -0.05, -0.3),
}
POSITION_RANGE: float = 0.1  # +- metres in x and y
YAW_RANGE: float = np.pi / 3  # +- 60 degrees
MIN_SEPARATION: float = 0.2  # metres between any two targets and the broom's start

# Nominal phase durations (s): hold, travel, stroke dust 1, travel, stroke dust 2, travel, into pan.
PHASES: tuple[float, ...] = (0.6, 2.0, 1.2, 1.8, 1.2, 1.8, 1.4)
TIMING_JITTER: float = 0.04  # relative std of each phase duration
STROKE_HALF_LENGTH: float = 0.04  # metres, stroke from -l to +l along a dust area's axis
PAN_STROKE_LENGTH: float = 0.10  # metres, stroke from -l to 0 along the pan's axis
APPROACH_LENGTH: float = 0.08  # metres: the broom comes down along the axis from this far behind
NOISE_SCALE: tuple[float, ...] = (0.003, 0.003, 0.002, 0.015)  # smooth noise std of x, y, z, angle
NOISE_WIDTH: float = 6.0  # time steps

# Rotational symmetry of each frame: a dust area is an ellipse, the same after half a turn, so its
# yaw is taken modulo pi (the branch nearest the training data); the pan has an opening, 2 pi.
SYMMETRY_PERIOD: dict[str, float] = {
    "robot": 2 * np.pi,
    "dust_pan": 2 * np.pi,
    "dust_1": np.pi,
    "dust_2": np.pi,
}

# Occlusions of the bundled set: demonstration index -> (frame, t0, t1) windows where it is unseen.
DEFAULT_OCCLUSIONS: dict[int, tuple[tuple[str, float, float], ...]] = {
    1: (("dust_2", 4.0, 7.0),),
    2: (("dust_1", 6.0, 10.0),),
    4: (("dust_pan", 0.0, 5.0),),
}


GLYPHS: dict[str, str] = {
    "robot": "robot_base", "dust_pan": "dust_pan", "dust_1": "dust_area", "dust_2": "dust_area",
}

TASK = Task(
    kind="dust",
    name="dust sweeping (Alizadeh et al. 2014)",
    frames=tuple(
        FrameSpec(
            name=name, color=FRAME_COLORS[name], movable=name != "robot", glyph=GLYPHS[name],
            symmetry_period=float(SYMMETRY_PERIOD[name]),
            offset=(0.0, 0.0, 0.0, TABLE_HEIGHT, 0.0),
        )
        for name in FRAME_NAMES
    ),
    output_names=OUTPUT_NAMES,
    output_units=OUTPUT_UNITS,
    position_dims=(0, 1, 2),
    heading_dim=3,
    workspace=(TABLE_X, TABLE_Y),
    surface_height=TABLE_HEIGHT,
    has_table=True,
    time_range=(0.0, DURATION),
    n_steps=N_STEPS,
    default_poses={name: tuple(float(v) for v in NOMINAL_POSES[name]) for name in FRAME_NAMES},
    tool="broom",
    default_n_components=6,
    focus_frame="dust_1",
)
"""The dust task's description: what the Session, the view and the recorder read."""


def planar_frame(x: float, y: float, yaw: float, z: float = TABLE_HEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """Frame of a planar pose on the table.

    Parameters
    ----------
    x, y : float
        Position on the table (m).
    yaw : float
        Orientation of the principal axis about the vertical (rad).
    z : float
        Height of the frame origin (m), the table by default.

    Returns
    -------
    A : (5, 5) array, ``blockdiag(1, R_z(yaw), 1)``
    b : (5,) array, ``[0, x, y, z, yaw]``
    """
    values = np.array([x, y, z, yaw], dtype=float)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"planar frame: pose must be finite, got x={x}, y={y}, z={z}, yaw={yaw}")
    c, s = np.cos(values[3]), np.sin(values[3])
    A = np.eye(DIM)
    A[1:3, 1:3] = [[c, -s], [s, c]]
    b = np.concatenate([[0.0], values])
    return A, b


def default_poses() -> dict[str, tuple[float, float, float]]:
    """The nominal frame poses ``{name: (x, y, yaw)}``; the robot is at ``(0, 0, 0)`` and fixed."""
    return {name: tuple(float(v) for v in NOMINAL_POSES[name]) for name in FRAME_NAMES}


def _pose(name: str, value: object) -> tuple[float, float, float]:
    try:
        x, y, yaw = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"pose of {name!r} must be three numbers (x, y, yaw), got {value!r}") from None
    if not np.all(np.isfinite([x, y, yaw])):
        raise ValueError(f"pose of {name!r} must be finite, got {(x, y, yaw)}")
    return x, y, yaw


def task_parameters(
    poses: Mapping[str, Sequence[float]],
    t: np.ndarray,
    available: Mapping[str, bool | np.ndarray] | None = None,
    reference_yaws: Mapping[str, float] | None = None,
) -> TaskParameters:
    """Task parameters of the dust task for given frame poses and availability.

    :meth:`Task.task_parameters` of :data:`TASK`: poses of ``dust_pan``, ``dust_1``, ``dust_2``
    (the robot frame is fixed at ``(0, 0, 0)`` and always observed), availability per frame, and
    reference yaws around which each frame's angle branch is chosen (dust areas are symmetric under
    half a turn, so their yaw is taken modulo pi). Default reference: the nominal yaws.

    Returns
    -------
    TaskParameters with ``A (T, 4, 5, 5)``, ``b (T, 4, 5)``, ``available (T, 4)``.
    """
    return TASK.task_parameters(poses, t, available=available, reference_yaws=reference_yaws)


def poses_from_frames(b: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """Frame poses ``{name: (x, y, yaw)}`` read back from ``b (4, 5)`` (or ``(T, 4, 5)``, first step)."""
    b = np.asarray(b, dtype=float)
    if b.ndim == 3:
        b = b[0]
    if b.shape != (len(FRAME_NAMES), DIM):
        raise ValueError(f"dust task frames: b must have shape {(len(FRAME_NAMES), DIM)}, got {b.shape}")
    return {name: (float(b[j, 1]), float(b[j, 2]), float(b[j, 4])) for j, name in enumerate(FRAME_NAMES)}


def _check_occlusions(
    occlusions: Sequence[tuple[str, float, float]], where: str
) -> list[tuple[str, float, float]]:
    checked = []
    for item in occlusions:
        try:
            name, t0, t1 = item
            t0, t1 = float(t0), float(t1)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: an occlusion must be (frame, t0, t1), got {item!r}") from None
        if name not in FRAME_NAMES:
            raise ValueError(f"{where}: unknown frame {name!r}; frames are {list(FRAME_NAMES)}")
        if name == "robot":
            raise ValueError(f"{where}: the robot frame is always observed; occlude a dust frame or the pan")
        if not (np.isfinite(t0) and np.isfinite(t1) and t0 <= t1):
            raise ValueError(f"{where}: occlusion window of {name!r} must have t0 <= t1, got ({t0}, {t1})")
        checked.append((name, t0, t1))
    return checked


class DustSweepDemonstrator:
    """Seeded simulator of a human demonstrating the dust-sweeping task.

    Parameters
    ----------
    seed : int
        Seed of the random generator; the same seed gives the same sequence of demonstrations.
    n_steps : int
        Time steps per demonstration, evenly spaced over ``[0, duration]``.
    duration : float
        Length of a demonstration (s).
    """

    def __init__(self, seed: int = 0, n_steps: int = N_STEPS, duration: float = DURATION) -> None:
        if int(n_steps) < 10:
            raise ValueError(f"demonstrator: n_steps must be at least 10, got {n_steps}")
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"demonstrator: duration must be positive, got {duration}")
        self.seed = int(seed)
        self.n_steps = int(n_steps)
        self.duration = float(duration)
        self.t = np.linspace(0.0, self.duration, self.n_steps)
        self.rng = np.random.default_rng(self.seed)

    def sample_poses(self) -> dict[str, tuple[float, float, float]]:
        """Random target poses on the table around the nominal ones, kept apart from each other.

        Returns
        -------
        dict name -> (x, y, yaw), the robot at ``(0, 0, 0)``.
        """
        start = np.array(START_POSE[:2])
        for _ in range(1000):
            poses = {"robot": (0.0, 0.0, 0.0)}
            for name in TARGET_NAMES:
                x0, y0, yaw0 = NOMINAL_POSES[name]
                dx, dy = self.rng.uniform(-POSITION_RANGE, POSITION_RANGE, 2)
                dyaw = self.rng.uniform(-YAW_RANGE, YAW_RANGE)
                poses[name] = (float(x0 + dx), float(y0 + dy), float(yaw0 + dyaw))
            points = [start] + [np.array(poses[name][:2]) for name in TARGET_NAMES]
            apart = all(
                np.linalg.norm(p - q) >= MIN_SEPARATION for i, p in enumerate(points) for q in points[i + 1 :]
            )
            inside = all(
                TABLE_X[0] <= p[0] <= TABLE_X[1] and TABLE_Y[0] <= p[1] <= TABLE_Y[1] for p in points
            )
            if apart and inside:
                return {name: poses[name] for name in FRAME_NAMES}
        raise RuntimeError("demonstrator: could not place the targets apart on the table")

    def trajectory(self, poses: Mapping[str, Sequence[float]]) -> np.ndarray:
        """Simulate one demonstration for given target poses.

        Parameters
        ----------
        poses : mapping name -> (x, y, yaw) of ``dust_1``, ``dust_2``, ``dust_pan``

        Returns
        -------
        (T, 5) array ``[t, x, y, z, angle]``.
        """
        rng = self.rng
        targets = {name: _pose(name, poses[name]) for name in TARGET_NAMES}
        phases = np.array(PHASES) * (1.0 + TIMING_JITTER * rng.standard_normal(len(PHASES)))
        phases = np.maximum(phases, 0.2 * np.array(PHASES))
        bounds = np.concatenate([[0.0], np.cumsum(phases)]) * (self.duration / phases.sum())

        def on_target(name: str, u: float) -> np.ndarray:
            x, y, yaw = targets[name]
            return np.array([x + u * np.cos(yaw), y + u * np.sin(yaw)])

        half = STROKE_HALF_LENGTH * (1.0 + 0.1 * rng.standard_normal(2))
        pan = PAN_STROKE_LENGTH * (1.0 + 0.1 * rng.standard_normal())
        strokes = [(-half[0], half[0]), (-half[1], half[1]), (-pan, 0.0)]
        start_xy = np.array(START_POSE[:2]) + 0.005 * rng.standard_normal(2)
        start_z = START_POSE[2] + 0.003 * rng.standard_normal()
        start_angle = START_POSE[3] + 0.02 * rng.standard_normal()
        contact = TABLE_HEIGHT + CONTACT_HEIGHT
        lift = TABLE_HEIGHT + LIFT_HEIGHT

        # Each channel is a sum of minimum-jerk submovements: start + sum of displacements.
        xy_moves, z_moves, a_moves = [], [], []
        xy_now, z_now, a_now = start_xy, start_z, start_angle
        for k, name in enumerate(TARGET_NAMES):
            leave, arrive, end = bounds[1 + 2 * k], bounds[2 + 2 * k], bounds[3 + 2 * k]
            travel, stay = arrive - leave, end - arrive
            u0, u1 = strokes[k]
            yaw = targets[name][2]
            # Travel lifted towards a point behind the stroke, then come down along the axis.
            via = on_target(name, u0 - APPROACH_LENGTH)
            xy_moves += [(leave, leave + 0.7 * travel, via - xy_now)]
            xy_moves += [(leave + 0.45 * travel, arrive, on_target(name, u0) - via)]
            z_moves += [(leave, leave + 0.35 * travel, [lift - z_now])]
            z_moves += [(arrive - 0.4 * travel, arrive, [contact - lift])]
            # Turn the broom to the target's principal axis before it comes down.
            a_moves += [(leave + 0.05 * travel, leave + 0.7 * travel, [yaw - a_now])]
            # Stroke along the axis on the table (into the pan at the end, then rest there).
            if name == "dust_pan":
                stroke = (arrive + 0.1 * stay, arrive + 0.7 * stay)
            else:
                stroke = (arrive + 0.15 * stay, end - 0.15 * stay)
            xy_moves += [(*stroke, on_target(name, u1) - on_target(name, u0))]
            xy_now, z_now, a_now = on_target(name, u1), contact, yaw
        xy = submovements(self.t, start_xy, xy_moves)
        z = submovements(self.t, [start_z], z_moves)
        angle = submovements(self.t, [start_angle], a_moves)
        outputs = np.column_stack([xy, z, angle])
        outputs += smooth_noise(rng, self.n_steps, 4, NOISE_SCALE, NOISE_WIDTH)
        return np.column_stack([self.t, outputs])

    def demonstrate(
        self,
        poses: Mapping[str, Sequence[float]] | None = None,
        occlusions: Sequence[tuple[str, float, float]] = (),
        name: str = "demonstration",
    ) -> Demonstration:
        """One demonstration with its frames and the camera's availability of each frame.

        Parameters
        ----------
        poses : mapping name -> (x, y, yaw), optional
            Target poses; sampled with ``sample_poses`` when None.
        occlusions : sequence of (frame, t0, t1)
            Windows (s, inclusive) during which the camera does not see a frame (not the robot).
        name : str
            Used in error messages.

        Returns
        -------
        Demonstration with ``data (T, 5)``, ``A (T, 4, 5, 5)``, ``b (T, 4, 5)``, ``available (T, 4)``.
        """
        poses = self.sample_poses() if poses is None else poses
        windows = _check_occlusions(occlusions, name)
        data = self.trajectory(poses)
        available = np.ones((self.n_steps, len(FRAME_NAMES)), dtype=bool)
        for frame, t0, t1 in windows:
            available[(self.t >= t0) & (self.t <= t1), FRAME_NAMES.index(frame)] = False
        task = task_parameters(
            {k: poses[k] for k in TARGET_NAMES},
            self.t,
            reference_yaws={k: _pose(k, poses[k])[2] for k in TARGET_NAMES},
        )
        return Demonstration(data, task.A, task.b, available, name=name)


def _occlusions_for(
    occlusions: Mapping[int, Sequence[tuple[str, float, float]]] | None, n: int
) -> dict[int, list[tuple[str, float, float]]]:
    if occlusions is None:
        return {}
    result = {}
    for index, windows in occlusions.items():
        m = int(index)
        if not 0 <= m < n:
            if occlusions is DEFAULT_OCCLUSIONS:
                continue
            raise ValueError(f"occlusions: demonstration {index} does not exist (n = {n})")
        result[m] = _check_occlusions(windows, f"occlusions of demonstration {m}")
    return result


def generate_demonstrations(
    n: int = 6,
    seed: int = 0,
    occlusions: Mapping[int, Sequence[tuple[str, float, float]]] | None = DEFAULT_OCCLUSIONS,
) -> list[Demonstration]:
    """``n`` seeded demonstrations of the dust-sweeping task.

    Parameters
    ----------
    n : int
        Number of demonstrations (>= 1).
    seed : int
        Seed; the same ``(n, seed, occlusions)`` gives identical demonstrations.
    occlusions : mapping demo index -> sequence of (frame, t0, t1), or None
        Windows where the camera loses a frame. The default, ``DEFAULT_OCCLUSIONS``, is the bundled
        set's (entries beyond ``n`` are dropped); None or ``{}`` for none.

    Returns
    -------
    list of Demonstration, each ``T = 200`` steps over 0..10 s with data ``[t, x, y, z, angle]``.
    """
    demos, _ = _generate(n, seed, occlusions)
    return demos


def generate_dataset(
    n: int = 6,
    seed: int = 0,
    occlusions: Mapping[int, Sequence[tuple[str, float, float]]] | None = DEFAULT_OCCLUSIONS,
) -> DemoSet:
    """``generate_demonstrations`` wrapped in a ``DemoSet`` with names, units, poses and how it was made."""
    demos, poses = _generate(n, seed, occlusions)
    return DemoSet(
        demos=demos,
        frame_names=FRAME_NAMES,
        output_names=OUTPUT_NAMES,
        output_units=OUTPUT_UNITS,
        poses=poses,
        meta={"task": "dust_sweep", **generation_meta(n, seed, occlusions)},
        task=TASK,
    )


def _generate(
    n: int, seed: int, occlusions: Mapping[int, Sequence[tuple[str, float, float]]] | None
) -> tuple[list[Demonstration], list[dict[str, tuple[float, float, float]]]]:
    if int(n) != n or n < 1:
        raise ValueError(f"demonstrations: n must be a positive integer, got {n}")
    n = int(n)
    windows = _occlusions_for(occlusions, n)
    demonstrator = DustSweepDemonstrator(seed)
    demos, poses = [], []
    for m in range(n):
        pose = demonstrator.sample_poses()
        demos.append(demonstrator.demonstrate(pose, windows.get(m, ()), name=f"demonstration {m}"))
        poses.append(pose)
    seen = np.any([demo.available.any(axis=0) for demo in demos], axis=0)
    if not seen.all():
        missing = [FRAME_NAMES[j] for j in np.flatnonzero(~seen)]
        raise ValueError(
            f"demonstrations: frame(s) {missing} are never observed; every frame must be seen "
            "in at least one demonstration for the model to learn it"
        )
    return demos, poses


def generation_meta(
    n: int, seed: int, occlusions: Mapping[int, Sequence[tuple[str, float, float]]] | None
) -> dict:
    """JSON-serialisable description of how a dust dataset was generated."""
    windows = _occlusions_for(occlusions, int(n))
    return {
        "generator": "workbench.tasks.dust.generate_demonstrations",
        "n": int(n),
        "seed": int(seed),
        "occlusions": {str(m): [list(w) for w in ws] for m, ws in sorted(windows.items())},
    }
