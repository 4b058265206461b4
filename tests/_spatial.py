"""A hand-built 3D demonstration set: a tool that goes to a cup then to a box, both turned in 3D.

Each demonstration places the cup and the box at known positions and rotations (built here with
elementary rotation matrices, not through the code under test) and moves the tool from a start
point to a point fixed in the cup's axes, then to a point fixed in the box's axes, so the motion
seen from each frame is consistent across demonstrations around that frame's phase.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.model import Demonstration
from workbench.tasks.demoset import DemoSet

FRAMES = ("cup", "box")
CUP_POINT = np.array([0.0, 0.0, 0.08])  # above the cup, in its axes
BOX_POINT = np.array([0.0, 0.0, 0.12])  # above the box, in its axes
START = np.array([0.0, 0.0, 0.4])


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def scene(m: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{name: (R (3, 3), p (3,))}`` of demonstration ``m``: known, distinct 3D rotations."""
    rng = np.random.default_rng(100 + m)
    cup_p = np.array([0.4, 0.2, 0.05]) + rng.uniform(-0.1, 0.1, 3)
    box_p = np.array([0.5, -0.25, 0.1]) + rng.uniform(-0.1, 0.1, 3)
    cup_R = rot_z(0.6 * m - 0.5) @ rot_y(0.25 + 0.1 * m) @ rot_x(-0.2 * m)
    box_R = rot_z(-0.4 * m + 0.3) @ rot_y(-0.3) @ rot_x(0.35 - 0.1 * m)
    return {"cup": (cup_R, cup_p), "box": (box_R, box_p)}


def demo(m: int, n_steps: int = 60, duration: float = 3.0, extra: int = 0) -> Demonstration:
    """Demonstration ``m`` with data ``(t, x, y, z[, extra zeros...])`` and frames
    ``A = blockdiag(1, R, I)``, ``b = (0, p, 0)``."""
    frames = scene(m)
    t = np.linspace(0.0, duration, n_steps)
    s = t / duration
    cup = frames["cup"][0] @ CUP_POINT + frames["cup"][1]
    box = frames["box"][0] @ BOX_POINT + frames["box"][1]
    first, second = _min_jerk(2 * s)[:, None], _min_jerk(2 * s - 1)[:, None]
    xyz = START + first * (cup - START) + second * (box - cup)
    d = 4 + extra
    data = np.column_stack([t, xyz, np.zeros((n_steps, extra))])
    A = np.tile(np.eye(d), (n_steps, 2, 1, 1))
    b = np.zeros((n_steps, 2, d))
    for j, name in enumerate(FRAMES):
        R, p = frames[name]
        A[:, j, 1:4, 1:4] = R
        b[:, j, 1:4] = p
    return Demonstration(data, A, b, np.ones((n_steps, 2), dtype=bool), name=f"demo {m}")


def demoset(n: int = 4, n_steps: int = 60, extra: int = 0, poses: bool = False) -> DemoSet:
    """``n`` demonstrations; ``poses`` gives each one's 7-number poses (as an importer would),
    from scipy's quaternion of the hand-built rotation."""
    from scipy.spatial.transform import Rotation

    pose_dicts = []
    if poses:
        for m in range(n):
            pose_dicts.append(
                {
                    name: (*p, *Rotation.from_matrix(R).as_quat(scalar_first=True))
                    for name, (R, p) in scene(m).items()
                }
            )
    names = ("x", "y", "z") + tuple(f"e{k}" for k in range(extra))
    return DemoSet(
        demos=[demo(m, n_steps, extra=extra) for m in range(n)],
        frame_names=FRAMES,
        output_names=names,
        output_units=("m",) * len(names),
        poses=pose_dicts,
        meta={"source": "hand-built 3D set"},
    )


def turned_about_z(base: DemoSet, yaw: float = 0.3, keep_poses: bool = True) -> DemoSet:
    """``base`` with every frame's rotation replaced by ``R_z(yaw)`` and its height by 0.05 (a
    planar set's frames: turned about the vertical, on a table)."""
    demos = []
    for d in base.demos:
        A, b = d.A.copy(), d.b.copy()
        A[..., 1:4, 1:4] = rot_z(yaw)
        b[..., 3] = 0.05
        demos.append(Demonstration(d.data, A, b, d.available))
    return DemoSet(
        demos, base.frame_names, base.output_names, base.output_units, poses=base.poses if keep_poses else []
    )
