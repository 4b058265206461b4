"""The workbench file format: its constants, where files live (the bundled set, the ``.json``
sidecar beside an ``.npz``) and the low-level helpers the dataset and model files share: strict
JSON conversion, writing and reading an ``.npz`` + ``.json`` pair, and the checks whose
``ValueError`` names the file and what is wrong. Imports nothing from the other io submodules.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1
DATASET_FORMAT = "workbench-dataset"
MODEL_FORMAT = "workbench-model"
BUNDLED_NAME = "dust_sweep.npz"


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
