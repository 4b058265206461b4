"""Parsing helpers shared by the sub-commands: numbers, ``NAME=VALUES`` assignments and frame poses
given on the command line, checked against the model's task."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence

import numpy as np

from workbench.model.settings import SETTINGS
from workbench.tasks.task import Task


def setting_help(name: str, default_text: str | None = None) -> str:
    """A flag's help from the model setting's spec: its line of help and its default."""
    spec = SETTINGS[name]
    return f"{spec.help} ({default_text or f'default {spec.default}'})"


def numbers(text: str, count: int, what: str, allow_deg_last: bool = False) -> list[float]:
    """``count`` comma-separated finite numbers of ``text`` (the last may end in ``deg``)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != count:
        raise ValueError(f"{what}: expected {count} comma-separated numbers, got {text!r}")
    values = []
    for k, part in enumerate(parts):
        scale = 1.0
        if allow_deg_last and k == count - 1 and part.lower().endswith("deg"):
            part, scale = part[:-3], np.pi / 180.0
        try:
            value = float(part) * scale
        except ValueError:
            raise ValueError(f"{what}: {part!r} is not a number (in {text!r})") from None
        if not np.isfinite(value):
            raise ValueError(f"{what}: {part!r} is not a finite number")
        values.append(value)
    return values


def assignment(text: str, what: str) -> tuple[str, str]:
    """``(name, values)`` of ``NAME=VALUES``."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"{what}: expected NAME=VALUES, got {text!r}")
    return name.strip(), value


def frame_poses(
    items: Sequence[str], task: Task, start: Mapping[str, Sequence[float]] | None = None
) -> dict[str, tuple[float, ...]]:
    """The poses of ``task``'s frames: ``start`` (default: the task's default poses) with each
    ``--pose FRAME=X,Y,YAW`` (or ``X,Y,Z,ROLL,PITCH,YAW`` for 3D frames) of ``items`` applied."""
    poses = dict(task.default_poses)
    poses.update(start or {})
    for item in items:
        name, value = assignment(item, "--pose")
        task.frame(name)  # ValueError naming the frames if unknown
        if name not in task.movable_frames:
            raise ValueError(f"--pose: the {name} frame is fixed at {task.default_poses[name]}")
        if len(task.pose_coordinates) != 3:  # 3D frames: x, y, z, roll, pitch, yaw (rad)
            values = numbers(value, len(task.pose_coordinates), f"--pose {item}")
            changes = dict(zip(task.pose_coordinates, values, strict=True))
            try:
                poses[name] = task.moved_pose(name, poses[name], changes)
            except ValueError as error:
                raise ValueError(f"--pose {item}: {error}") from None
            continue
        x, y, yaw = numbers(value, 3, f"--pose {item}", allow_deg_last=True)
        if not task.in_workspace(x, y):
            raise ValueError(f"--pose {item}: ({x:g}, {y:g}) is outside the workspace {task.workspace}")
        poses[name] = (x, y, yaw)
    return poses


def check_hidden(names: Sequence[str], task: Task) -> None:
    """``ValueError`` for a ``--hide FRAME`` that is unknown or fixed."""
    for name in names:
        task.frame(name)
        if name not in task.movable_frames:
            raise ValueError(f"--hide: the {name} frame is fixed and always observed")


def k_range(text: str, flag: str) -> list[int]:
    """``"A:B"`` (or ``"A"``) given to ``flag`` as ``[A, ..., B]``, with ``1 <= A <= B``."""
    first, sep, last = text.partition(":")
    try:
        a, b = int(first), int(last if sep else first)
    except ValueError:
        raise ValueError(f"{flag}: expected A:B with whole numbers, e.g. 2:10, got {text!r}") from None
    if a < 1 or b < a:
        raise ValueError(f"{flag} {text}: need 1 <= A <= B (K is a number of Gaussians), e.g. 2:10")
    return list(range(a, b + 1))


def add_pose_argument(parser: argparse.ArgumentParser) -> None:
    """``--pose FRAME=X,Y,YAW`` (repeatable), read by :func:`frame_poses`."""
    parser.add_argument(
        "--pose",
        action="append",
        default=[],
        metavar="FRAME=X,Y,YAW",
        help="frame pose in the task's units and radians (append 'deg' to YAW for degrees); "
        "X,Y,Z,ROLL,PITCH,YAW (radians, extrinsic x-y-z) for a task with 3D frames; "
        "repeatable; others keep their default pose",
    )
