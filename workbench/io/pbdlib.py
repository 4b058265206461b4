"""pbdlib-matlab import: demonstrations in the ``Data02.mat`` layout (``load_pbdlib_mat``) and new
situations in the ``taskParams.mat`` layout (``load_pbdlib_task_params``), read with scipy and
checked field by field, each error naming the file and the MATLAB field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.io.files import require_regular_file
from workbench.model import Demonstration, TaskParameters

# -- pbdlib-matlab -------------------------------------------------------------------------------


def _loadmat(path: str | Path, variable: str, what: str) -> np.ndarray:
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    path = require_regular_file(path, f"{what} {Path(path)}")
    try:
        content = loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError:  # scipy's word for MATLAB's HDF5-based v7.3 format
        raise ValueError(
            f"{what} {path}: a MATLAB v7.3 file, which scipy cannot read; re-save it in MATLAB "
            "with save(..., '-v7')"
        ) from None
    except (OSError, ValueError, TypeError, MatReadError) as error:
        raise ValueError(f"{what} {path}: not a readable MATLAB file ({error or 'empty file'})") from None
    if variable not in content:
        found = sorted(k for k in content if not k.startswith("__"))
        raise ValueError(f"{what} {path}: no variable {variable!r} (found {found})")
    return np.atleast_1d(content[variable])


def _float_array(value: object, path: Path, what: str, field: str) -> np.ndarray:
    """``value`` as a float array, or a ValueError naming the file and the MATLAB field."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        kind = type(value).__name__
        raise ValueError(
            f"{what} {path}: field {field} must hold numbers, got a {kind} ({error})"
        ) from None


def _frames(item: object, path: Path, what: str, where: str, dim: int | None) -> tuple[np.ndarray, ...]:
    frames = getattr(item, "p", None)
    if frames is None:
        raise ValueError(f"{what} {path}: {where} has no field 'p' (the task frames)")
    A, b = [], []
    for j, frame in enumerate(np.atleast_1d(frames)):
        if not hasattr(frame, "A") or not hasattr(frame, "b"):
            raise ValueError(f"{what} {path}: {where}, frame {j + 1} lacks field 'A' or 'b'")
        A.append(_float_array(frame.A, path, what, f"{where}.p({j + 1}).A"))
        b.append(_float_array(frame.b, path, what, f"{where}.p({j + 1}).b").reshape(-1))
    d = dim if dim is not None else A[0].shape[0]
    for j, (a, v) in enumerate(zip(A, b, strict=True)):
        if a.shape != (d, d) or v.shape != (d,):
            raise ValueError(
                f"{what} {path}: {where}, frame {j + 1}: A must be ({d}, {d}) and b ({d},), "
                f"got {a.shape} and {v.shape}"
            )
    return np.stack(A), np.stack(b)


def _check_time_scale(time_scale: float) -> float:
    time_scale = float(time_scale)
    if not (np.isfinite(time_scale) and time_scale > 0):
        raise ValueError(f"time_scale must be a positive number, got {time_scale}")
    return time_scale


def load_pbdlib_mat(path: str | Path, time_scale: float = 1.0) -> list[Demonstration]:
    """Import demonstrations in pbdlib-matlab's ``Data02.mat`` layout.

    The file holds a struct array ``s``: ``s[n].Data0`` ``(d, T)`` with time in row 0, and
    ``s[n].p[j].A`` ``(d, d)``, ``s[n].p[j].b`` ``(d,)`` constant frames.

    Parameters
    ----------
    path : str or Path
    time_scale : float
        Factor applied to the time row of the data and to ``b[0]`` (pbdlib's demo_TPGMR01 uses 0.1).
        ``A`` is kept, so the local time is scaled too, as in pbdlib.

    Returns
    -------
    list of Demonstration with ``data (T, d)``, ``A (T, P, d, d)``, ``b (T, P, d)``, all observed.
    """
    what = "pbdlib file"
    path = Path(path)
    time_scale = _check_time_scale(time_scale)
    samples = _loadmat(path, "s", what)
    demos = []
    for n, sample in enumerate(samples):
        raw = getattr(sample, "Data0", None)
        if raw is None:
            raise ValueError(f"{what} {path}: s({n + 1}) has no field 'Data0'")
        raw = _float_array(raw, path, what, f"s({n + 1}).Data0")
        if raw.ndim != 2 or raw.shape[0] < 2:
            raise ValueError(f"{what} {path}: s({n + 1}).Data0 must be (d, T) with d >= 2, got {raw.shape}")
        data = raw.T.copy()
        data[:, 0] *= time_scale
        A, b = _frames(sample, path, what, f"s({n + 1})", data.shape[1])
        b[:, 0] *= time_scale
        try:
            demos.append(Demonstration(data, A, b, name=f"{path.name} s({n + 1})"))
        except ValueError as error:
            raise ValueError(f"{what} {path}: {error}") from None
    if not demos:
        raise ValueError(f"{what} {path}: 's' holds no demonstrations")
    return demos


def load_pbdlib_task_params(
    path: str | Path, t: np.ndarray | int, time_scale: float = 1.0
) -> list[TaskParameters]:
    """Import new situations in pbdlib-matlab's ``taskParams.mat`` layout.

    The file holds a struct array ``taskParams``: ``taskParams[n].p[j].A`` ``(d, d)`` and
    ``taskParams[n].p[j].b`` ``(d,)``.

    Parameters
    ----------
    path : str or Path
    t : (T,) array of reproduction times, or the number of steps T
        The frames are constant; only the number of steps is used.
    time_scale : float
        Factor applied to ``b[0]``, as in ``load_pbdlib_mat``.

    Returns
    -------
    list of TaskParameters, each ``A (T, P, d, d)``, ``b (T, P, d)``, all frames observed.
    """
    what = "pbdlib task parameters"
    path = Path(path)
    time_scale = _check_time_scale(time_scale)
    n_steps = int(t) if np.ndim(t) == 0 else len(np.asarray(t))
    if n_steps < 1:
        raise ValueError(f"{what} {path}: need at least one time step, got {n_steps}")
    situations = _loadmat(path, "taskParams", what)
    tasks = []
    for n, situation in enumerate(situations):
        A, b = _frames(situation, path, what, f"taskParams({n + 1})", None)
        b[:, 0] *= time_scale
        try:
            tasks.append(TaskParameters(A, b, n_steps=n_steps))
        except ValueError as error:
            raise ValueError(f"{what} {path}: taskParams({n + 1}): {error}") from None
    return tasks
