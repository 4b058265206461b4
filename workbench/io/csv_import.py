"""Your own trajectories as CSV: one file per demonstration -> a :class:`DemoSet`.

A file's first line names its columns:

- ``t``: time in seconds, increasing;
- the outputs, one column each (any names, e.g. ``x, y, z`` of the tool), in the order given;
- each task frame as a group of columns ``<frame>_<coordinate>``: a *planar* frame is
  ``<frame>_x, <frame>_y, <frame>_yaw`` (yaw in radians), a *3D* frame
  ``<frame>_x, <frame>_y, <frame>_z, <frame>_qw, <frame>_qx, <frame>_qy, <frame>_qz`` (a unit
  quaternion, scalar first). A group with other coordinates is not a frame: its columns are outputs.

A frame whose cells are all empty (or NaN) in a row is not seen at that step (the paper's
``V_n``). A planar frame turns the first two outputs and moves them by ``(x, y)``:
``A = blockdiag(1, R_z(yaw), I)``, ``b = (0, x, y, 0, ...)``; a 3D frame does the same to the first
three outputs with the quaternion's rotation. Further outputs (a heading, a gripper) are left alone.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from workbench.io.files import require_regular_file
from workbench.model import Demonstration
from workbench.tasks.demoset import DemoSet

__all__ = ["PLANAR", "SPATIAL", "import_csv"]

PLANAR = ("x", "y", "yaw")
SPATIAL = ("x", "y", "z", "qw", "qx", "qy", "qz")
MAX_BYTES = 512 * 2**20
"""The largest CSV file read (512 MiB; a 100 Hz hour with six 3D frames is about 200 MiB)."""
_GROUP = re.compile(r"^(.+)_(x|y|z|yaw|qw|qx|qy|qz)$")


def import_csv(paths: Sequence[str | Path]) -> DemoSet:
    """Read one demonstration per CSV file (see the module docstring for the columns).

    Parameters
    ----------
    paths : the files, one per demonstration; all with the same columns

    Returns
    -------
    DemoSet
        Frames in the order of their first column, outputs in column order, poses of each frame
        at its first observed step; the task is inferred from the frames when the set is served.

    Raises
    ------
    ValueError
        Naming the file, row and column: an unreadable file, columns that differ between files,
        no ``t`` column or no frame, a frame only partly given in a row, a non-finite time or
        output, a time that does not increase, a zero quaternion.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("import: give at least one CSV file, one per demonstration")
    tables = [_read(path) for path in paths]
    header = tables[0][0]
    for path, (columns, _) in zip(paths[1:], tables[1:], strict=True):
        if columns != header:
            raise ValueError(f"{path}: its columns {columns} differ from {paths[0].name}'s {header}")
    outputs, frames = _layout(header, paths[0])
    demos, poses = [], []
    for path, (_, values) in zip(paths, tables, strict=True):
        demo, pose = _demonstration(path, header, values, outputs, frames)
        demos.append(demo)
        poses.append(pose)
    return DemoSet(demos, tuple(frames), tuple(outputs), ("",) * len(outputs), poses,
                   meta={"importer": "csv", "sources": [str(p) for p in paths]})


def _read(path: Path) -> tuple[list[str], np.ndarray]:
    """The header and the cells ``(rows, columns)`` as floats (an empty cell is NaN)."""
    require_regular_file(path, f"import: {path}")
    if path.stat().st_size > MAX_BYTES:
        raise ValueError(f"import: {path} is larger than {MAX_BYTES // 2**20} MiB")
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if len(rows) < 3:
        raise ValueError(f"{path}: needs a header line and at least two rows of numbers")
    header = [name.strip() for name in rows[0]]
    values = np.full((len(rows) - 1, len(header)), np.nan)
    for i, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise ValueError(f"{path} line {i + 2}: {len(row)} cells, the header has {len(header)}")
        for j, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    values[i, j] = float(cell)
                except ValueError:
                    raise ValueError(f"{path} line {i + 2}, column {header[j]!r}: {cell!r} is not "
                                     "a number") from None
    return header, values


def _layout(header: list[str], path: Path) -> tuple[list[str], dict[str, tuple[str, ...]]]:
    """The output columns and each frame's kind (its coordinates), in column order."""
    if not header or header[0] != "t" or header.count("t") != 1:
        raise ValueError(f"{path}: the first column must be 't' (time in seconds), got {header[:1]}")
    if len(set(header)) != len(header):
        raise ValueError(f"{path}: repeated column names in {header}")
    groups: dict[str, set[str]] = {}
    for name in header[1:]:
        match = _GROUP.match(name)
        if match:
            groups.setdefault(match.group(1), set()).add(match.group(2))
    frames = {n: PLANAR if c == set(PLANAR) else SPATIAL for n, c in groups.items()
              if c in (set(PLANAR), set(SPATIAL))}
    framed = {f"{n}_{c}" for n, kind in frames.items() for c in kind}
    outputs = [name for name in header[1:] if name not in framed]
    if not frames:
        raise ValueError(f"{path}: no frame columns: give <frame>_x, <frame>_y, <frame>_yaw (planar) "
                         "or <frame>_x/_y/_z/_qw/_qx/_qy/_qz (3D) for each task frame")
    need = max(2 if kind == PLANAR else 3 for kind in frames.values())
    if len(outputs) < need:
        raise ValueError(f"{path}: the frames move the first {need} outputs, but only {outputs} are "
                         "outputs")
    return outputs, frames


def _demonstration(path: Path, header: list[str], values: np.ndarray, outputs: list[str],
                   frames: dict[str, tuple[str, ...]]) -> tuple[Demonstration, dict]:
    column = {name: j for j, name in enumerate(header)}
    data = values[:, [column["t"], *(column[o] for o in outputs)]]
    bad = np.flatnonzero(~np.all(np.isfinite(data), axis=1))
    if bad.size:
        raise ValueError(f"{path} line {bad[0] + 2}: t and every output need a number")
    if np.any(np.diff(data[:, 0]) <= 0):
        row = int(np.flatnonzero(np.diff(data[:, 0]) <= 0)[0]) + 3
        raise ValueError(f"{path} line {row}: t must increase from row to row")
    T, d = data.shape
    A = np.tile(np.eye(d), (T, len(frames), 1, 1))
    b = np.zeros((T, len(frames), d))
    available = np.zeros((T, len(frames)), dtype=bool)
    poses = {}
    for k, (name, kind) in enumerate(frames.items()):
        cells = values[:, [column[f"{name}_{c}"] for c in kind]]
        given = np.isfinite(cells)
        partly = np.flatnonzero(given.any(axis=1) & ~given.all(axis=1))
        if partly.size:
            raise ValueError(f"{path} line {partly[0] + 2}: frame {name!r} is only partly given; "
                             "fill all its columns or leave them all empty (not seen)")
        seen = given.all(axis=1)
        if not seen.any():
            continue
        rotation, position = _poses(cells[seen], kind, path, name)
        n = position.shape[1]
        A[seen, k, 1:1 + n, 1:1 + n] = rotation
        b[seen, k, 1:1 + n] = position
        A[~seen, k], b[~seen, k] = np.nan, np.nan  # not seen: the model ignores what is there
        available[:, k] = seen
        poses[name] = tuple(float(v) for v in cells[seen][0])
    return Demonstration(data, A, b, available), poses


def _poses(cells: np.ndarray, kind: tuple[str, ...], path: Path, name: str) -> tuple[np.ndarray, ...]:
    """Rotations ``(n, k, k)`` and positions ``(n, k)`` of a frame's observed rows."""
    if kind == PLANAR:
        c, s = np.cos(cells[:, 2]), np.sin(cells[:, 2])
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2), cells[:, :2]
    quaternion = cells[:, 3:7]
    norm = np.linalg.norm(quaternion, axis=1)
    if np.any(norm < 1e-9):
        raise ValueError(f"{path}: frame {name!r} has a zero quaternion (qw, qx, qy, qz)")
    rotation = Rotation.from_quat(quaternion[:, [1, 2, 3, 0]] / norm[:, None])  # scipy: scalar last
    return rotation.as_matrix(), cells[:, :3]
