"""Demonstration-set files: ``save_dataset`` writes a DemoSet as an ``.npz`` + ``.json`` pair and
``load_dataset`` reads one back, checking every array and sidecar field (or imports a pbdlib
``.mat`` file, or the bundled dust-sweeping set when no path is given).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from workbench import __version__
from workbench.io.files import (
    DATASET_FORMAT,
    FORMAT_VERSION,
    _names,
    _npz_path,
    _read_pair,
    _require,
    _require_side,
    _shape,
    _write_pair,
    bundled_dataset_path,
)
from workbench.io.pbdlib import load_pbdlib_mat
from workbench.model import Demonstration
from workbench.tasks.demoset import DemoSet
from workbench.tasks.registry import task_named
from workbench.tasks.task import Task

# -- datasets ------------------------------------------------------------------------------------


def save_dataset(path: str | Path, demoset: DemoSet) -> Path:
    """Write a demonstration set to ``path`` (``.npz``) and its sidecar (``.json``).

    Arrays: ``data (N, d)``, ``A (N, P, d, d)``, ``b (N, P, d)``, ``available (N, P)`` (the
    demonstrations concatenated), ``lengths (M,)`` and ``frame_names (P,)``. The sidecar carries
    the set's task description, except for a named task (``meta.task``, e.g. ``"dust_sweep"``):
    its description, default K included, lives in its module only, so no file overrides it.

    Returns
    -------
    Path of the ``.npz`` file.
    """
    path = _npz_path(path, "dataset")
    if not isinstance(demoset, DemoSet):
        raise ValueError(f"dataset {path}: expected a DemoSet, got {type(demoset).__name__}")
    data, A, b, available, lengths = demoset.stacked()
    arrays = {
        "data": data,
        "A": A,
        "b": b,
        "available": available,
        "lengths": lengths,
        "frame_names": np.array(demoset.frame_names),
    }
    sidecar = {
        "format": DATASET_FORMAT,
        "format_version": FORMAT_VERSION,
        "workbench_version": __version__,
        "n_demos": demoset.n_demos,
        "n_steps": lengths,
        "dim": demoset.dim,
        "frame_names": demoset.frame_names,
        "output_names": demoset.output_names,
        "output_units": demoset.output_units,
        "time_unit": "s",
        "poses": [{name: list(p) for name, p in pose.items()} for pose in demoset.poses],
        "unobserved": demoset.unobserved_windows(),
        "meta": demoset.meta,
    }
    named = (demoset.meta or {}).get("task")
    if isinstance(named, str) and demoset.task is not None and demoset.task == task_named(named):
        pass  # a named task's description lives in its module (``meta.task`` names it), not in a copy
    elif demoset.task is not None:
        sidecar["task"] = demoset.task.to_json()
    _write_pair(path, arrays, sidecar)
    return path


def _pbdlib_demoset(path: Path, time_scale: float) -> DemoSet:
    """A pbdlib-matlab ``.mat`` file as a DemoSet with generic names."""
    demos = load_pbdlib_mat(path, time_scale)
    P, d = demos[0].n_frames, demos[0].dim
    return DemoSet(
        demos=demos,
        frame_names=tuple(f"frame_{j + 1}" for j in range(P)),
        output_names=tuple(f"x{i + 1}" for i in range(d - 1)),
        output_units=("",) * (d - 1),
        meta={"source": str(path), "importer": "pbdlib-matlab", "time_scale": float(time_scale)},
    )


def _checked_arrays(arrays: Mapping[str, np.ndarray], path: Path, what: str):
    """``data (N, d)``, ``A (N, P, d, d)``, ``b (N, P, d)``, ``available (N, P)`` bool and
    ``lengths (M,)`` positive, adding up to ``N``; ``ValueError`` naming the array otherwise."""
    data, A, b, available, lengths = (arrays[k] for k in ("data", "A", "b", "available", "lengths"))
    if data.ndim != 2:
        raise ValueError(f"{what} {path}: array 'data' must be (N, d), got shape {data.shape}")
    N, d = data.shape
    if A.ndim != 4:
        raise ValueError(f"{what} {path}: array 'A' must be (N, P, d, d), got shape {A.shape}")
    P = A.shape[1]
    _shape(A, (N, P, d, d), "A", path, what)
    _shape(b, (N, P, d), "b", path, what)
    _shape(available, (N, P), "available", path, what)
    if available.dtype != bool:
        raise ValueError(f"{what} {path}: array 'available' must be boolean, got {available.dtype}")
    if lengths.ndim != 1 or not np.issubdtype(lengths.dtype, np.integer) or np.any(lengths < 1):
        raise ValueError(f"{what} {path}: array 'lengths' must be positive integers, got {lengths}")
    if int(lengths.sum()) != N:
        raise ValueError(f"{what} {path}: 'lengths' add up to {int(lengths.sum())} but 'data' has {N} rows")
    return data, A, b, available, lengths


def _checked_sidecar(side: Mapping, arrays: Mapping, P: int, n_demos: int, path: Path, what: str):
    """The sidecar's frame names, checked against the arrays' and the frame and demonstration
    counts, and its one pose dict per demonstration."""
    frame_names = _names(side["frame_names"], "frame_names", path, what)
    npz_names = _names(arrays["frame_names"], "frame_names", path, what)
    if frame_names != npz_names:
        raise ValueError(
            f"{what} {path}: sidecar frame names {list(frame_names)} do not match the arrays' "
            f"{list(npz_names)}; the .json does not belong to this .npz"
        )
    if len(frame_names) != P:
        raise ValueError(f"{what} {path}: {len(frame_names)} frame names for {P} frames")
    if side["n_demos"] != n_demos:
        raise ValueError(
            f"{what} {path}: sidecar says {side['n_demos']} demonstrations, the arrays hold {n_demos}"
        )
    if not isinstance(side["poses"], list) or len(side["poses"]) != n_demos:
        raise ValueError(f"{what} {path}: sidecar 'poses' must list one dict per demonstration")
    return frame_names


def load_dataset(path: str | Path | None = None, time_scale: float = 1.0) -> DemoSet:
    """Read a demonstration set written by ``save_dataset`` (or a pbdlib ``.mat`` file).

    Parameters
    ----------
    path : str or Path, optional
        ``.npz`` dataset with its ``.json`` sidecar; None for the bundled ``static/dust_sweep.npz``.
        A ``.mat`` file is imported with ``load_pbdlib_mat``.
    time_scale : float
        Only for ``.mat`` files: factor applied to time (pbdlib's demo_TPGMR01 uses 0.1).

    Returns
    -------
    DemoSet
    """
    what = "dataset"
    if path is None:
        path = bundled_dataset_path()
        if not path.exists():
            raise ValueError(
                f"{what} {path}: the bundled set is missing; regenerate it with "
                "`workbench demos --out static/dust_sweep.npz --seed 0 --n 6`"
            )
    path = Path(path)
    if path.suffix == ".mat":
        return _pbdlib_demoset(path, time_scale)
    path = _npz_path(path, what)
    if float(time_scale) != 1.0:
        raise ValueError(f"{what} {path}: time_scale applies to pbdlib .mat imports only")
    arrays, side = _read_pair(path, what, DATASET_FORMAT)
    _require(arrays, ("data", "A", "b", "available", "lengths", "frame_names"), path, what)
    _require_side(side, ("frame_names", "output_names", "output_units", "n_demos", "poses"), path, what)
    data, A, b, available, lengths = _checked_arrays(arrays, path, what)
    P = A.shape[1]
    frame_names = _checked_sidecar(side, arrays, P, len(lengths), path, what)
    starts = np.concatenate([[0], np.cumsum(lengths)])
    demos = []
    for m in range(len(lengths)):
        rows = slice(int(starts[m]), int(starts[m + 1]))
        try:
            demo = Demonstration(data[rows], A[rows], b[rows], available[rows], name=f"demonstration {m}")
            demos.append(demo)
        except ValueError as error:
            raise ValueError(f"{what} {path}: {error}") from None
    try:
        return DemoSet(
            demos=demos,
            frame_names=frame_names,
            output_names=_names(side["output_names"], "output_names", path, what),
            output_units=_names(side["output_units"], "output_units", path, what),
            poses=[dict(pose) for pose in side["poses"]],
            meta=dict(side.get("meta") or {}),
            task=_stored_task(side, path, what),
        )
    except (TypeError, ValueError) as error:
        raise ValueError(f"{what} {path}: {error}") from None


def _stored_task(side: Mapping, path: Path, what: str) -> Task | None:
    """The task a sidecar carries: its ``"task"`` description, the task its ``meta.task`` names
    (the project's earlier dust files say ``"dust_sweep"``), else None (inferred from the frames)."""
    if side.get("task") is not None:
        try:
            return Task.from_json(side["task"])
        except ValueError as error:
            raise ValueError(f"{what} {path}: {error}") from None
    named = (side.get("meta") or {}).get("task")
    return task_named(named) if isinstance(named, str) else None
