"""Save and load demonstration sets and fitted models (``.npz`` + ``.json`` sidecar); pbdlib import.

Every file is a pair: ``name.npz`` holds the arrays (written and read with ``allow_pickle=False``)
and ``name.json`` beside it holds what a person or another tool wants to read: frame names, output
names and units, frame poses, model parameters, the package version and the format version.
Loading checks both and raises ``ValueError`` naming the file and what is wrong.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from workbench import __version__
from workbench.model import TPGMM, Demonstration, TaskParameters
from workbench.tasks import dust
from workbench.tasks.demoset import DemoSet
from workbench.tasks.task import Task

__all__ = [
    "DemoSet",
    "FORMAT_VERSION",
    "bundled_dataset_path",
    "load_dataset",
    "load_model",
    "load_pbdlib_mat",
    "load_pbdlib_task_params",
    "save_dataset",
    "save_model",
    "sidecar_path",
    "to_json",
    "write_sidecar",
]

FORMAT_VERSION = 1
DATASET_FORMAT = "workbench-dataset"
MODEL_FORMAT = "workbench-model"
BUNDLED_NAME = "dust_sweep.npz"


def bundled_dataset_path() -> Path:
    """Path of the bundled dust-sweeping set ``static/dust_sweep.npz``."""
    package = Path(__file__).resolve().parent
    for candidate in (package / "static" / BUNDLED_NAME, package.parent / "static" / BUNDLED_NAME):
        if candidate.exists():
            return candidate
    return package.parent / "static" / BUNDLED_NAME


def sidecar_path(path: str | Path) -> Path:
    """The JSON sidecar beside an ``.npz`` file: same stem, ``.json``."""
    return Path(path).with_suffix(".json")


# -- low-level helpers ---------------------------------------------------------------------------


def _npz_path(path: str | Path, what: str) -> Path:
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"{what} {path}: the file name must end in .npz (a .json sidecar goes beside it)")
    return path


def to_json(value: object) -> object:
    """Plain JSON values from numpy scalars/arrays, tuples, Paths and mappings (keys as str).

    The one converter of the package (sidecars here, ``events.jsonl`` and the rerun event log in
    :mod:`workbench.recording`): strict, so what is written is standard JSON that reads back as
    it was.

    Raises
    ------
    ValueError
        For a non-finite float (NaN or +-inf has no JSON spelling) or a value of another type.
    """
    if isinstance(value, Mapping):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, np.generic):
        return to_json(value.item())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"cannot store the non-finite number {value} as JSON (it has no JSON spelling)")
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise ValueError(f"cannot store a {type(value).__name__} as JSON: {value!r}")


def _dumps(value: object, level: int = 0) -> str:
    """JSON with objects and nested lists indented, lists of plain values on one line."""
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(value, dict) and value:
        items = [f"{inner}{json.dumps(k)}: {_dumps(v, level + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(value, list) and any(isinstance(v, dict | list) for v in value):
        return "[\n" + ",\n".join(f"{inner}{_dumps(v, level + 1)}" for v in value) + f"\n{pad}]"
    return json.dumps(value, allow_nan=False)


def write_sidecar(path: str | Path, sidecar: Mapping) -> Path:
    """Write ``sidecar`` as JSON beside ``path`` (same stem, ``.json``); returns the sidecar's path."""
    side = sidecar_path(path)
    side.parent.mkdir(parents=True, exist_ok=True)
    side.write_text(_dumps(to_json(sidecar)) + "\n", encoding="utf-8")
    return side


def _write_pair(path: Path, arrays: Mapping[str, np.ndarray], sidecar: Mapping) -> None:
    text = _dumps(to_json(sidecar))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as handle:  # a file object: numpy must not append another .npz
        np.savez_compressed(handle, **arrays)
    sidecar_path(path).write_text(text + "\n", encoding="utf-8")


def _read_pair(path: Path, what: str, expected_format: str) -> tuple[dict[str, np.ndarray], dict]:
    if not path.exists():
        raise ValueError(f"{what} {path}: file not found")
    side = sidecar_path(path)
    if not side.exists():
        raise ValueError(
            f"{what} {path}: its JSON sidecar {side.name} is missing; "
            "workbench files are .npz + .json pairs written by workbench.io"
        )
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{what} {path}: not an .npz file (an .npz is a zip archive of .npy arrays)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as error:
        raise ValueError(
            f"{what} {path}: holds object arrays, which are never loaded (allow_pickle=False): {error}"
        ) from None
    except (OSError, EOFError) as error:
        raise ValueError(f"{what} {path}: not a readable .npz file ({error})") from None
    try:
        sidecar = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{what} {path}: sidecar {side.name} is not valid JSON ({error})") from None
    if not isinstance(sidecar, dict):
        raise ValueError(f"{what} {path}: sidecar {side.name} must hold a JSON object")
    found = sidecar.get("format")
    if found != expected_format:
        raise ValueError(
            f"{what} {path}: sidecar {side.name} says format {found!r}, expected {expected_format!r}"
        )
    version = sidecar.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise ValueError(
            f"{what} {path}: format version {version!r} is not supported (this workbench reads "
            f"versions up to {FORMAT_VERSION}; upgrade the package)"
        )
    return arrays, sidecar


def _require(arrays: Mapping[str, np.ndarray], keys: Sequence[str], path: Path, what: str) -> None:
    missing = [key for key in keys if key not in arrays]
    if missing:
        raise ValueError(f"{what} {path}: missing array(s) {missing}; found {sorted(arrays)}")


def _require_side(sidecar: Mapping, keys: Sequence[str], path: Path, what: str) -> None:
    missing = [key for key in keys if key not in sidecar]
    if missing:
        raise ValueError(f"{what} {path}: sidecar {sidecar_path(path).name} lacks {missing}")


def _shape(array: np.ndarray, shape: tuple, name: str, path: Path, what: str) -> None:
    if array.shape != shape:
        raise ValueError(f"{what} {path}: array {name!r} has shape {array.shape}, expected {shape}")


def _names(values: object, name: str, path: Path, what: str) -> tuple[str, ...]:
    if not isinstance(values, list | tuple | np.ndarray) or not all(
        isinstance(v, str | np.str_) for v in values
    ):
        raise ValueError(f"{what} {path}: {name} must be a list of strings, got {values!r}")
    return tuple(str(v) for v in values)


# -- datasets ------------------------------------------------------------------------------------


def save_dataset(path: str | Path, demoset: DemoSet) -> Path:
    """Write a demonstration set to ``path`` (``.npz``) and its sidecar (``.json``).

    Arrays: ``data (N, d)``, ``A (N, P, d, d)``, ``b (N, P, d)``, ``available (N, P)`` (the
    demonstrations concatenated), ``lengths (M,)`` and ``frame_names (P,)``.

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
    if demoset.task is not None:
        sidecar["task"] = demoset.task.to_json()
    _write_pair(path, arrays, sidecar)
    return path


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
        demos = load_pbdlib_mat(path, time_scale)
        P, d = demos[0].n_frames, demos[0].dim
        return DemoSet(
            demos=demos,
            frame_names=tuple(f"frame_{j + 1}" for j in range(P)),
            output_names=tuple(f"x{i + 1}" for i in range(d - 1)),
            output_units=("",) * (d - 1),
            meta={"source": str(path), "importer": "pbdlib-matlab", "time_scale": float(time_scale)},
        )
    path = _npz_path(path, what)
    if float(time_scale) != 1.0:
        raise ValueError(f"{what} {path}: time_scale applies to pbdlib .mat imports only")
    arrays, side = _read_pair(path, what, DATASET_FORMAT)
    _require(arrays, ("data", "A", "b", "available", "lengths", "frame_names"), path, what)
    _require_side(side, ("frame_names", "output_names", "output_units", "n_demos", "poses"), path, what)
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
    frame_names = _names(side["frame_names"], "frame_names", path, what)
    npz_names = _names(arrays["frame_names"], "frame_names", path, what)
    if frame_names != npz_names:
        raise ValueError(
            f"{what} {path}: sidecar frame names {list(frame_names)} do not match the arrays' "
            f"{list(npz_names)}; the .json does not belong to this .npz"
        )
    if len(frame_names) != P:
        raise ValueError(f"{what} {path}: {len(frame_names)} frame names for {P} frames")
    if side["n_demos"] != len(lengths):
        raise ValueError(
            f"{what} {path}: sidecar says {side['n_demos']} demonstrations, the arrays hold {len(lengths)}"
        )
    if not isinstance(side["poses"], list) or len(side["poses"]) != len(lengths):
        raise ValueError(f"{what} {path}: sidecar 'poses' must list one dict per demonstration")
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
    """The task a sidecar carries: its ``"task"`` description, the dust task for the project's
    earlier dust files (``meta.task == "dust_sweep"``), else None (inferred from the frames)."""
    if side.get("task") is not None:
        try:
            return Task.from_json(side["task"])
        except ValueError as error:
            raise ValueError(f"{what} {path}: {error}") from None
    if (side.get("meta") or {}).get("task") == "dust_sweep":
        return dust.TASK
    return None


# -- models --------------------------------------------------------------------------------------

_MODEL_ARRAYS = (
    "priors",
    "means",
    "covariances",
    "n_iter",
    "converged",
    "log_likelihood",
    "log_likelihood_history",
    "frame_names",
)


def save_model(path: str | Path, model: TPGMM, meta: Mapping | None = None) -> Path:
    """Write a fitted TPGMM to ``path`` (``.npz``) and its sidecar (``.json``).

    Parameters
    ----------
    path : str or Path ending in ``.npz``
    model : fitted TPGMM
    meta : mapping, optional
        JSON-serialisable information stored in the sidecar and returned by ``load_model``; its
        ``frame_names``, ``output_names`` and ``output_units`` (if given) describe the model, and
        ``reference_yaws`` lets a reproduction choose angle branches near the training data.

    Returns
    -------
    Path of the ``.npz`` file.
    """
    path = _npz_path(path, "model")
    if not isinstance(model, TPGMM) or not hasattr(model, "priors_"):
        raise ValueError(f"model {path}: expected a fitted TPGMM; call fit(demos) before saving")
    meta = dict(meta or {})
    P, K, d = model.means_.shape
    frame_names = tuple(meta.get("frame_names") or (f"frame_{j + 1}" for j in range(P)))
    output_names = tuple(meta.get("output_names") or (f"x{i + 1}" for i in range(d - 1)))
    output_units = tuple(meta.get("output_units") or ("",) * (d - 1))
    if len(frame_names) != P or len(output_names) != d - 1 or len(output_units) != d - 1:
        raise ValueError(
            f"model {path}: meta names do not fit the model ({P} frames, {d - 1} outputs): "
            f"frame_names={list(frame_names)}, output_names={list(output_names)}"
        )
    meta.update(frame_names=frame_names, output_names=output_names, output_units=output_units)
    arrays = {
        "priors": np.asarray(model.priors_, dtype=float),
        "means": np.asarray(model.means_, dtype=float),
        "covariances": np.asarray(model.covariances_, dtype=float),
        "n_iter": np.asarray(int(model.n_iter_)),
        "converged": np.asarray(bool(model.converged_)),
        "log_likelihood": np.asarray(float(model.log_likelihood_)),
        "log_likelihood_history": np.asarray(model.log_likelihood_history_, dtype=float),
        "frame_names": np.array(frame_names),
    }
    sidecar = {
        "format": MODEL_FORMAT,
        "format_version": FORMAT_VERSION,
        "workbench_version": __version__,
        "model": type(model).__name__,
        "params": model.get_params(),
        "n_components": K,
        "n_frames": P,
        "dim": d,
        "frame_names": frame_names,
        "output_names": output_names,
        "output_units": output_units,
        "n_iter": int(model.n_iter_),
        "converged": bool(model.converged_),
        "log_likelihood": float(model.log_likelihood_),
        "meta": meta,
    }
    _write_pair(path, arrays, sidecar)
    return path


def load_model(path: str | Path) -> tuple[TPGMM, dict]:
    """Read a model written by ``save_model`` and rebuild the fitted TPGMM.

    Returns
    -------
    model : TPGMM with ``priors_``, ``means_``, ``covariances_``, ``n_iter_``, ``converged_``,
        ``log_likelihood_``, ``log_likelihood_history_``, ``n_frames_``, ``n_features_`` set, so
        ``reproduce`` gives the same result as the model that was saved.
    meta : dict, the ``meta`` given to ``save_model`` with ``frame_names``, ``output_names`` and
        ``output_units`` filled in.
    """
    what = "model"
    path = _npz_path(path, what)
    arrays, side = _read_pair(path, what, MODEL_FORMAT)
    _require(arrays, _MODEL_ARRAYS, path, what)
    _require_side(side, ("params", "frame_names", "meta"), path, what)
    priors, means, covs = arrays["priors"], arrays["means"], arrays["covariances"]
    if means.ndim != 3:
        raise ValueError(f"{what} {path}: array 'means' must be (P, K, d), got shape {means.shape}")
    P, K, d = means.shape
    _shape(priors, (K,), "priors", path, what)
    _shape(covs, (P, K, d, d), "covariances", path, what)
    for name, array in (("priors", priors), ("means", means), ("covariances", covs)):
        if not np.issubdtype(array.dtype, np.floating) or not np.all(np.isfinite(array)):
            raise ValueError(f"{what} {path}: array {name!r} must hold finite floats")
    if np.any(priors < 0) or not np.isclose(priors.sum(), 1.0, atol=1e-8):
        raise ValueError(f"{what} {path}: 'priors' must be non-negative and sum to 1, got {priors}")
    if not np.allclose(covs, np.swapaxes(covs, -1, -2), atol=1e-10):
        raise ValueError(f"{what} {path}: 'covariances' are not symmetric")
    if np.any(np.linalg.eigvalsh(covs) <= 0):
        raise ValueError(f"{what} {path}: 'covariances' are not positive definite")
    frame_names = _names(side["frame_names"], "frame_names", path, what)
    if frame_names != _names(arrays["frame_names"], "frame_names", path, what) or len(frame_names) != P:
        raise ValueError(
            f"{what} {path}: sidecar frame names {list(frame_names)} do not match the arrays "
            f"({list(arrays['frame_names'])}, {P} frames); the .json does not belong to this .npz"
        )
    params = side["params"]
    if not isinstance(params, dict):
        raise ValueError(f"{what} {path}: sidecar 'params' must be an object")
    try:
        model = TPGMM(**params)
    except TypeError as error:
        raise ValueError(f"{what} {path}: sidecar 'params' do not fit TPGMM ({error})") from None
    reg = model.reg
    if isinstance(reg, bool) or not isinstance(reg, int | float) or not (math.isfinite(reg) and reg >= 0):
        raise ValueError(f"{what} {path}: sidecar 'params' has reg={reg!r}; it must be a number >= 0")
    if model.n_components != K:
        raise ValueError(
            f"{what} {path}: params say n_components={model.n_components} but the arrays hold {K} components"
        )
    model.priors_ = priors.astype(float)
    model.means_ = means.astype(float)
    model.covariances_ = covs.astype(float)
    model.n_iter_ = int(arrays["n_iter"])
    model.converged_ = bool(arrays["converged"])
    model.log_likelihood_ = float(arrays["log_likelihood"])
    model.log_likelihood_history_ = np.asarray(arrays["log_likelihood_history"], dtype=float)
    model.n_frames_ = P
    model.n_features_ = d
    meta = side["meta"] if isinstance(side["meta"], dict) else {}
    meta = dict(meta)
    meta.setdefault("frame_names", list(frame_names))
    meta.setdefault("output_names", side.get("output_names", [f"x{i + 1}" for i in range(d - 1)]))
    meta.setdefault("output_units", side.get("output_units", [""] * (d - 1)))
    return model, meta


# -- pbdlib-matlab -------------------------------------------------------------------------------


def _loadmat(path: str | Path, variable: str, what: str) -> np.ndarray:
    from scipy.io import loadmat

    path = Path(path)
    if not path.exists():
        raise ValueError(f"{what} {path}: file not found")
    try:
        content = loadmat(path, squeeze_me=True, struct_as_record=False)
    except (OSError, ValueError, TypeError, NotImplementedError) as error:
        raise ValueError(f"{what} {path}: not a readable MATLAB file ({error})") from None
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
