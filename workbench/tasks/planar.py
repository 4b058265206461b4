"""Planar tasks inferred from data: frames that rotate about the vertical axis and translate.

:func:`infer_planar_task` reads, for each frame, the shape ``S_j = G(-yaw) A`` and the offset
``c_j`` of the first demonstration (see :mod:`workbench.tasks.task`) after checking that every
observed frame of every demonstration has that form:

- time is left alone: ``A[0] = e_0``, ``A[:, 0] = e_0``, ``b[0] = 0``;
- the ``(x, y)`` block (outputs 0 and 1) is a scaled rotation or a scaled reflection (no shear),
  and is not coupled with the other outputs;
- the other outputs (a height ``z`` and/or a heading) are at most two. An output ``k`` is a
  *heading* when ``A[k, k] = 1`` and ``b[k] - yaw`` is the same in every demonstration for each
  frame while some frame's yaw varies (the broom angle of the dust task); the other one is ``z``;
- the shape and offset are the same in every demonstration and step (the pose varies, the frame
  does not).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from workbench.tasks.demoset import DemoSet
from workbench.tasks.task import DEFAULT_N_COMPONENTS, FrameSpec, Task

__all__ = ["PALETTE", "frame_arrays", "infer_planar_task", "observed_frame", "task_for", "with_task"]

PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
)
"""Frame colours of inferred tasks, in frame order (repeated past eight frames)."""
WORKSPACE_MARGIN = 0.15
"""Margin around the demonstrations and frames, as a fraction of their larger extent."""
INFERRED_N_COMPONENTS = DEFAULT_N_COMPONENTS
"""Default K of an inferred task (pbdlib's demo_TPGMR01 uses 3 on its planar data)."""
TOL = 1e-6


def _rotation(yaw: np.ndarray, d: int) -> np.ndarray:
    """``G(yaw)``: ``(..., d, d)`` identities with the ``(x, y)`` rows rotated by ``yaw (...)``."""
    G = np.broadcast_to(np.eye(d), yaw.shape + (d, d)).copy()
    c, s = np.cos(yaw), np.sin(yaw)
    G[..., 1, 1], G[..., 1, 2], G[..., 2, 1], G[..., 2, 2] = c, -s, s, c
    return G


def _check_form(A: np.ndarray, b: np.ndarray, where: str) -> None:
    """``ValueError`` unless frames ``A (n, d, d)``, ``b (n, d)`` leave time alone, have a
    shear-free ``(x, y)`` block and no coupling between ``(x, y)`` and the other outputs."""
    d = A.shape[-1]
    e0 = np.eye(d)[0]
    if not (
        np.allclose(A[:, 0, :], e0, atol=TOL)
        and np.allclose(A[:, :, 0], e0, atol=TOL)
        and np.allclose(b[:, 0], 0.0, atol=TOL)
    ):
        raise ValueError(
            f"{where} transforms time (A[0] must be e_0, A[:, 0] e_0 and b[0] 0 for a planar task); "
            "use the library (workbench.model) for such frames"
        )
    xy = A[:, 1:3, 1:3]
    gram = np.swapaxes(xy, -1, -2) @ xy
    scale2 = gram[:, 0, 0]
    if np.any(scale2 < 1e-12) or not np.allclose(
        gram, scale2[:, None, None] * np.eye(2), rtol=1e-5, atol=TOL
    ):
        raise ValueError(
            f"{where} has a shear or unequal scales in its (x, y) block; a planar task needs a scaled "
            "rotation or reflection"
        )
    if d > 3 and not (
        np.allclose(A[:, 1:3, 3:], 0.0, atol=TOL) and np.allclose(A[:, 3:, 1:3], 0.0, atol=TOL)
    ):
        raise ValueError(f"{where} couples the (x, y) outputs with the others; a planar task cannot")


def frame_arrays(demoset: DemoSet, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observed ``A (n, d, d)``, ``b (n, d)`` of frame ``j`` over all demonstrations, and the
    demonstration index of each row."""
    As, bs, owners = [], [], []
    for m, demo in enumerate(demoset.demos):
        seen = demo.available[:, j]
        As.append(demo.A[seen, j])
        bs.append(demo.b[seen, j])
        owners.append(np.full(int(seen.sum()), m))
    return np.concatenate(As), np.concatenate(bs), np.concatenate(owners)


def _heading_dims(demoset: DemoSet, frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> list[int]:
    """Outputs (data columns, 1-based) that behave as a heading shifted by the frame's yaw."""
    d = demoset.dim
    found = []
    for k in range(3, d):
        yaw_varies, consistent = False, True
        for A, b, _ in frames:
            yaw = np.arctan2(A[:, 2, 1], A[:, 1, 1])
            off_diagonal = np.concatenate(
                [np.delete(A[:, k], k, axis=1), np.delete(A[:, :, k], k, axis=1)], axis=1
            )
            if not (np.allclose(A[:, k, k], 1.0, atol=TOL) and np.allclose(off_diagonal, 0.0, atol=TOL)):
                consistent = False
                break
            shift = np.angle(np.exp(1j * (b[:, k] - yaw)) / np.exp(1j * (b[0, k] - yaw[0])))
            consistent &= bool(np.allclose(shift, 0.0, atol=1e-6))
            yaw_varies |= bool(np.ptp(np.unwrap(yaw)) > 1e-6)
        if consistent and yaw_varies:
            found.append(k)
    return found


def observed_frame(demoset: DemoSet, j: int, name: str, check=None):
    """``(A, b, owners)`` of frame ``j`` (called ``name``) where it is observed, each
    demonstration's checked by ``check(A, b, what)`` (default: planar); ``ValueError`` if the
    frame is never observed."""
    A, b, owners = frame_arrays(demoset, j)
    if len(A) == 0:
        raise ValueError(
            f"frame {name!r} is never observed in any demonstration; a task needs each frame seen"
        )
    for m in np.unique(owners):
        (check or _check_form)(A[owners == m], b[owners == m], f"frame {name!r} of demonstration {m}")
    return A, b, owners


def _frame_spec(name: str, j: int, arrays, heading: int | None, d: int):
    """The FrameSpec of an observed frame (its fixed shape and offset, ``ValueError`` if they
    change between demonstrations) and its first pose ``(x, y, yaw)``."""
    A, b, owners = arrays
    yaw = np.arctan2(A[:, 2, 1], A[:, 1, 1])
    shapes = _rotation(-yaw, d) @ A
    offsets = b.copy()
    offsets[:, 1:3] = 0.0
    if heading is not None:
        offsets[:, 1 + heading] = np.angle(np.exp(1j * (b[:, 1 + heading] - yaw)))
    bad = np.flatnonzero(
        ~np.all(np.isclose(shapes, shapes[0], atol=1e-6).reshape(len(A), -1), axis=1)
        | ~np.all(np.isclose(offsets, offsets[0], atol=1e-6), axis=1)
    )
    if len(bad):
        raise ValueError(
            f"frame {name!r} of demonstration {owners[bad[0]]} differs from demonstration "
            f"{owners[0]} by more than a planar pose (its scale, reflection, height or heading "
            "offset changes); a planar task keeps them fixed"
        )
    shape = (
        None if np.allclose(shapes[0], np.eye(d), atol=1e-12) else tuple(map(tuple, shapes[0].tolist()))
    )
    offset = None if np.allclose(offsets[0], 0.0, atol=1e-12) else tuple(offsets[0].tolist())
    spec = FrameSpec(name=name, color=PALETTE[j % len(PALETTE)], shape=shape, offset=offset)
    return spec, (float(b[0, 1]), float(b[0, 2]), float(yaw[0]))


def infer_planar_task(demoset: DemoSet) -> Task:
    """The planar task of a demonstration set whose frames rotate about the vertical and translate.

    Parameters
    ----------
    demoset : DemoSet
        Outputs 0 and 1 are the planar position; up to two more outputs (a height, a heading).

    Returns
    -------
    Task of kind ``"planar"``: every frame movable, default poses those of the first
    demonstration, the workspace the extent of the demonstrations and frames plus a margin.

    Raises
    ------
    ValueError
        Naming the frame and demonstration whose frames cannot be read as planar poses, and why.
    """
    d = demoset.dim
    D = d - 1
    if not 2 <= D <= 4:
        raise ValueError(
            f"a planar task needs 2 to 4 outputs (x, y and at most a height and a heading), the data has {D}"
        )
    frames = [observed_frame(demoset, j, name) for j, name in enumerate(demoset.frame_names)]
    headings = _heading_dims(demoset, frames)
    if len(headings) > 1:
        raise ValueError(f"outputs {[k - 1 for k in headings]} all behave as headings; a planar task has one")
    heading = headings[0] - 1 if headings else None
    others = [k - 1 for k in range(3, d) if k - 1 != heading]
    if len(others) > 1:
        raise ValueError(
            f"outputs {others} are neither the planar position nor a heading; a planar task has at most a "
            "height (z) besides them"
        )
    specs, poses = [], {}
    for j, (name, arrays) in enumerate(zip(demoset.frame_names, frames, strict=True)):
        spec, poses[name] = _frame_spec(name, j, arrays, heading, d)
        specs.append(spec)
    position_dims = (0, 1) if not others else (0, 1, others[0])
    demo0 = demoset.demos[0]
    t = demo0.data[:, 0]
    return Task(
        kind="planar",
        name=str(demoset.meta.get("source", "planar task")),
        frames=tuple(specs),
        output_names=demoset.output_names,
        output_units=demoset.output_units,
        position_dims=position_dims,
        heading_dim=heading,
        workspace=_workspace(demoset, frames),
        surface_height=_surface_height(frames, position_dims),
        has_table=False,
        time_range=(float(t[0]), float(t[-1])),
        n_steps=int(len(t)),
        default_poses={n: (x, y, math.remainder(yaw, 2 * math.pi)) for n, (x, y, yaw) in poses.items()},
        tool="marker",
        default_n_components=INFERRED_N_COMPONENTS,
    )


def _workspace(demoset: DemoSet, frames) -> tuple[tuple[float, float], tuple[float, float]]:
    points = [demo.data[:, 1:3] for demo in demoset.demos] + [b[:, 1:3] for _, b, _ in frames]
    xy = np.concatenate(points)
    low, high = xy.min(axis=0), xy.max(axis=0)
    margin = WORKSPACE_MARGIN * max(float(np.max(high - low)), 1e-6)
    return (
        (float(low[0] - margin), float(high[0] + margin)),
        (float(low[1] - margin), float(high[1] + margin)),
    )


def _surface_height(frames, position_dims: tuple[int, ...]) -> float:
    if len(position_dims) < 3:
        return 0.0
    k = 1 + position_dims[2]
    return float(np.median(np.concatenate([b[:, k] for _, b, _ in frames])))


def task_for(demoset: DemoSet) -> Task:
    """The task of ``demoset``: the one it carries (``demoset.task``), else one inferred from it.

    A set whose poses are 3D (``(x, y, z, qw, qx, qy, qz)``, as the ROS bag importer gives) gets a
    spatial task (:func:`workbench.tasks.spatial.infer_spatial_task`); any other set a planar task
    when its frames are planar, else a spatial one when they are 3D rotations, else the
    ``ValueError`` of both inferences.
    """
    from workbench.tasks.spatial import infer_spatial_task

    if demoset.task is not None:
        return demoset.task
    if any(len(p) == 7 for pose in demoset.poses for p in pose.values()):
        return infer_spatial_task(demoset)
    try:
        return infer_planar_task(demoset)
    except ValueError as planar:
        try:
            return infer_spatial_task(demoset)
        except ValueError as spatial:
            raise ValueError(f"{planar}; nor is it a 3D task: {spatial}") from None


def with_task(demoset: DemoSet) -> DemoSet:
    """``demoset`` with its task set (:func:`task_for`) and each demonstration's frame poses filled
    in where missing (read from its frames at the first step each frame is observed)."""
    task = task_for(demoset)
    poses = []
    for demo, known in zip(demoset.demos, demoset.poses, strict=True):
        pose = dict(known)
        missing = [name for name in task.frame_names if name not in pose]
        if missing:
            first = np.argmax(demo.available, axis=0)  # (P,) first observed step per frame
            P = len(task.frames)
            read = task.poses_of(demo.A[first, np.arange(P)], demo.b[first, np.arange(P)])
            for j, name in enumerate(task.frame_names):
                if name in missing and demo.available[:, j].any():
                    pose[name] = read[name]
        poses.append(pose)
    return replace(demoset, poses=poses, task=task)
