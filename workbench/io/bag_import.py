"""``import_bags``: ROS bags of a tracked tool and tracked objects -> a 3D demonstration set.

One bag is one demonstration. Every pose is resolved in the ``world`` frame through the bag's
transform tree (``workbench.io.tf_tree``). Time is seconds from the demonstration's first tool
sample; the steps are the tool's own stamps, or a uniform grid at ``rate`` Hz. The data is
``(t, x, y, z)`` of the tool in metres; each task frame is ``A = blockdiag(1, R)``,
``b = (0, p)`` from the frame's pose ``(p, R)`` in the world, observed at a step when every
moving link between the world and it has a sample within ``max_gap`` of the step.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.io.bags import read_transforms
from workbench.io.tf_tree import TransformTree
from workbench.model import Demonstration
from workbench.tasks.demoset import DemoSet

OUTPUT_NAMES = ("x", "y", "z")
OUTPUT_UNITS = ("m", "m", "m")


def unobserved_frames(A: np.ndarray, b: np.ndarray, available: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A (T, P, d, d)`` and ``b (T, P, d)`` with NaN wherever ``available (T, P)`` is False.

    NaN is the model's "not seen" (``workbench.model.Demonstration`` checks a frame only where it
    is observed and stores the identity and 0 in its place), so no pose the tracker did not
    report, interpolated or held across its gap, ends up in the set.
    """
    hidden = ~available
    A, b = A.copy(), b.copy()
    A[hidden], b[hidden] = np.nan, np.nan
    return A, b


def _check_arguments(paths, tool, frames, world, rate, max_gap) -> tuple[list[Path], tuple[str, ...]]:
    if isinstance(paths, str | Path):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("import: no bags given; pass one bag per demonstration")
    frames = (frames,) if isinstance(frames, str) else tuple(str(f) for f in frames)
    if not frames:
        raise ValueError("import: no task frames given; name the tracked objects, e.g. frames=('cup', 'box')")
    if len(set(frames)) != len(frames):
        raise ValueError(f"import: frames {list(frames)} name a frame twice")
    if tool in frames:
        raise ValueError(f"import: the tool {tool!r} cannot also be a task frame")
    for name, value in (("rate", rate), ("max_gap", max_gap)):
        if value is not None and (isinstance(value, bool) or not np.isfinite(value) or value <= 0):
            unit = "Hz" if name == "rate" else "s"
            raise ValueError(f"import: {name} must be a positive number of {unit}, got {value!r}")
    if len({p.resolve() for p in paths}) != len(paths):
        raise ValueError("import: a bag is given twice; each bag is one demonstration")
    return paths, frames


def _check_names(trees: Sequence[TransformTree], tool: str, frames: tuple[str, ...], world: str) -> None:
    """The tool and the world must be in every tree, each frame in at least one."""
    for tree in trees:
        tree.require(tool, "tool")
        tree.require(world, "world frame")
    for name in frames:
        if not any(name in tree.frames for tree in trees):
            present = sorted({f for tree in trees for f in tree.frames})
            raise ValueError(
                f"import: frame {name!r} is never seen in any bag; frames present: {', '.join(present)}"
            )


def _grid(tree: TransformTree, tool: str, world: str, rate: float | None) -> np.ndarray:
    """Absolute times (tree seconds) of the steps: the tool's stamps, or ``rate`` Hz from its first."""
    stamps = tree.clock(tool, world).times
    if rate is None:
        return stamps
    n = int(np.floor((stamps[-1] - stamps[0]) * rate + 1e-9)) + 1
    return stamps[0] + np.arange(n) / rate


def _pose7(position: np.ndarray, rotation) -> tuple[float, ...]:
    """``(x, y, z, qw, qx, qy, qz)`` with ``qw >= 0``."""
    return (*map(float, position), *map(float, rotation.as_quat(canonical=True, scalar_first=True)))


def import_bags(
    paths: Sequence[str | Path] | str | Path,
    *,
    tool: str,
    frames: Sequence[str],
    world: str = "world",
    rate: float | None = None,
    max_gap: float | None = None,
) -> DemoSet:
    """Read ROS 1 ``.bag`` files or ROS 2 bag folders into a demonstration set, one bag each.

    Parameters
    ----------
    paths : bags, one per demonstration
    tool : frame whose position in ``world`` is the demonstrated movement
    frames : the task frames (tracked objects, or fixed frames such as a robot base)
    world : the frame every pose is expressed in
    rate : Hz of a uniform grid of steps from the first to the last tool sample (positions
        interpolated, rotations slerped); None for the tool's own stamps
    max_gap : seconds; a frame is observed at a step when each moving link between the world and
        it has a sample within this of the step (default 2.5 of that link's median period)

    Returns
    -------
    DemoSet
        ``data (T, 4)`` = ``(t, x, y, z)``, frames ``A (T, P, 4, 4)``, ``b (T, P, 4)``,
        ``available (T, P)``; ``poses`` holds each frame's ``(x, y, z, qw, qx, qy, qz)`` at its
        first observed step; ``task`` is None (inferred from the frames).

    Raises
    ------
    ValueError
        A bag cannot be read; the tool, world or a frame is not in a bag's tree (or a frame in no
        bag, or never observed while the tool moves); a link between them is missing.
    """
    paths, frames = _check_arguments(paths, tool, frames, world, rate, max_gap)
    trees = [TransformTree(read_transforms(path), f"bag {path}") for path in paths]
    _check_names(trees, tool, frames, world)
    demos, poses = [], []
    for path, tree in zip(paths, trees, strict=True):
        demo, pose = _demonstration(tree, tool, frames, world, rate, max_gap, path.name)
        demos.append(demo)
        poses.append(pose)
    for j, name in enumerate(frames):
        if not any(demo.available[:, j].any() for demo in demos):
            raise ValueError(
                f"import: frame {name!r} is never observed while the tool moves, in any bag; "
                "check the frame name, or raise max_gap if its transforms are sparse"
            )
    meta = {
        "importer": "workbench.io.import_bags",
        "sources": [str(p) for p in paths],
        "tool": tool,
        "world": world,
        "rate": rate,
        "max_gap": max_gap,
    }
    return DemoSet(demos, frame_names=frames, output_names=OUTPUT_NAMES, output_units=OUTPUT_UNITS,
                   poses=poses, meta=meta, task=None)


def _demonstration(
    tree: TransformTree, tool: str, frames: tuple[str, ...], world: str,
    rate: float | None, max_gap: float | None, name: str,
) -> tuple[Demonstration, dict[str, tuple[float, ...]]]:
    """One bag's demonstration and the pose of each frame at its first observed step."""
    t = _grid(tree, tool, world, rate)
    position, _ = tree.pose(tool, world, t, hold_gaps=False)
    T, P = len(t), len(frames)
    A = np.zeros((T, P, 4, 4))
    b = np.zeros((T, P, 4))
    available = np.zeros((T, P), dtype=bool)
    A[:, :, 0, 0] = 1.0
    poses = {}
    for j, frame in enumerate(frames):
        if frame not in tree.frames:  # this bag never saw it: unobserved throughout
            continue
        p, rotation = tree.pose(frame, world, t, max_gap)
        A[:, j, 1:, 1:] = rotation.as_matrix()
        b[:, j, 1:] = p
        available[:, j] = tree.observed(frame, world, t, max_gap)
        if available[:, j].any():
            first = int(np.argmax(available[:, j]))
            poses[frame] = _pose7(p[first], rotation[first])
    empty = ~available.any(axis=1)
    if empty.any():
        first = float(t[np.argmax(empty)] - t[0])
        raise ValueError(
            f"{tree.source}: none of the frames {', '.join(frames)} is observed at {int(empty.sum())} steps "
            f"(the first at t = {first:.2f} s); add a frame that is always observed (a fixed robot base)"
        )
    A, b = unobserved_frames(A, b, available)
    return Demonstration(np.column_stack([t - t[0], position]), A, b, available, name=tree.source), poses
