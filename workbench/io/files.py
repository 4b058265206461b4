"""The workbench file format: its constants, where files live (the bundled set, the ``.json``
sidecar beside an ``.npz``) and the low-level helpers the dataset and model files share: strict
JSON conversion, writing and reading an ``.npz`` + ``.json`` pair, and the checks whose
``ValueError`` names the file and what is wrong. Imports nothing from the other io submodules.
"""

from __future__ import annotations

import json
import math
import os
import stat
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from zlib import error as zlib_error

import numpy as np

FORMAT_VERSION = 1
DATASET_FORMAT = "workbench-dataset"
MODEL_FORMAT = "workbench-model"
BUNDLED_NAME = "dust_sweep.npz"
MAX_ARRAY_BYTES = 2**30
"""The most an ``.npz`` may hold uncompressed in all (1 GiB): a 100k-point tracked set with four
3D frames is about 60 MB; anything far larger is refused before it is read."""
MAX_SIDECAR_BYTES = 16 * 2**20
"""The largest ``.json`` sidecar read (16 MiB; the project's own are a few kB)."""


def bundled_dataset_path() -> Path:
    """Path of the bundled dust-sweeping set ``static/dust_sweep.npz``."""
    package = Path(__file__).resolve().parents[1]  # workbench/, above workbench/io/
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
    kind = type(value)  # the plain types first, by identity (an event line is all of them)
    if kind is str or kind is int or kind is bool or value is None:
        return value
    if kind is float:
        if not math.isfinite(value):
            raise ValueError(f"cannot store the non-finite number {value} as JSON (it has no JSON spelling)")
        return value
    if kind is dict:
        return {str(k): to_json(v) for k, v in value.items()}
    if kind is list or kind is tuple:
        return [to_json(v) for v in value]
    return _to_json_other(value)


def _to_json_other(value: object) -> object:
    """:func:`to_json` of any value (subclasses, numpy, paths, other mappings)."""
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


def require_regular_file(path: str | Path, label: str) -> Path:
    """``path`` if it names a regular file (links followed), else a ValueError that starts with
    ``label`` (e.g. ``"dataset d.npz"``) and says what it is.

    A FIFO would block the reader for ever and a device such as ``/dev/zero`` never ends, so
    neither is opened.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise ValueError(f"{label}: file not found") from None
    except OSError as error:
        raise ValueError(f"{label}: cannot be read ({error.strerror})") from None
    if not stat.S_ISREG(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device"
        raise ValueError(f"{label}: is {kind}, not a regular file; give a file")
    return path


def _check_npz_members(path: Path, what: str) -> None:
    """Read each ``.npy`` header of the archive and refuse, before any array is loaded, object
    arrays, arrays whose header disagrees with their stored size (a truncated or forged file) and
    archives larger than :data:`MAX_ARRAY_BYTES` uncompressed."""
    total = 0
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            with archive.open(info) as member:
                try:
                    version = np.lib.format.read_magic(member)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(member)
                except (ValueError, EOFError, OSError) as error:
                    raise ValueError(f"{what} {path}: array {name!r} is not a .npy array ({error})") from None
                header = member.tell()
            if dtype.hasobject:
                raise ValueError(
                    f"{what} {path}: array {name!r} is one of the object arrays (Python objects), "
                    "which are never loaded (allow_pickle=False); store numbers and strings only"
                )
            size = math.prod(shape) * dtype.itemsize
            if size != info.file_size - header:
                raise ValueError(
                    f"{what} {path}: array {name!r} is truncated or corrupt (its header says "
                    f"{shape} {dtype}, {size} bytes; the file holds {info.file_size - header})"
                )
            total += size
            if total > MAX_ARRAY_BYTES:
                raise ValueError(
                    f"{what} {path}: holds more than {MAX_ARRAY_BYTES // 2**20} MiB of arrays; "
                    "this is not a workbench file, or split the set"
                )


def _load_arrays(path: Path, what: str) -> dict[str, np.ndarray]:
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{what} {path}: not an .npz file (an .npz is a zip archive of .npy arrays)")
    try:
        _check_npz_members(path, what)
        with np.load(path, allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}
    except (OSError, EOFError, zipfile.BadZipFile, zlib_error) as error:
        raise ValueError(f"{what} {path}: not a readable .npz file ({error})") from None


def read_json_file(path: Path, label: str) -> object:
    """The JSON value in ``path``: a regular file of at most :data:`MAX_SIDECAR_BYTES`, nested at
    most as deep as Python's JSON reader allows; otherwise a ValueError that starts with
    ``label`` (e.g. ``"dataset d.npz: sidecar d.json"``)."""
    require_regular_file(path, label)
    with open(path, "rb") as handle:
        raw = handle.read(MAX_SIDECAR_BYTES + 1)
    if len(raw) > MAX_SIDECAR_BYTES:
        raise ValueError(f"{label} is larger than {MAX_SIDECAR_BYTES // 2**20} MiB: not a sidecar")
    try:
        return json.loads(raw.decode("utf-8"))
    except RecursionError:
        raise ValueError(f"{label} is nested too deeply to be a sidecar") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{label} is not valid JSON ({error})") from None


def _read_pair(path: Path, what: str, expected_format: str) -> tuple[dict[str, np.ndarray], dict]:
    require_regular_file(path, f"{what} {path}")
    side = sidecar_path(path)
    if not side.exists():
        raise ValueError(
            f"{what} {path}: its JSON sidecar {side.name} is missing; "
            "workbench files are .npz + .json pairs written by workbench.io"
        )
    arrays = _load_arrays(path, what)
    sidecar = read_json_file(side, f"{what} {path}: sidecar {side.name}")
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
