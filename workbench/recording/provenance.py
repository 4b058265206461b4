"""Where a session's demonstrations came from: file and content hashes of the dataset."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 hex digest of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def demoset_sha256(demoset: Any) -> str:
    """sha256 of a demonstration set's content (frame names, each demo's data, A, b, available)."""
    return demoset.content_sha256()


def dataset_path(session: Any) -> Path | None:
    """The session's dataset file, resolved (None if it has none)."""
    path = session.dataset_path
    return None if path is None else Path(path).resolve()


def dataset_record(path: Path | None, demoset: Any = None) -> dict:
    """Where the demonstrations came from and their hashes (file bytes and loaded content)."""
    record: dict[str, Any] = {"path": None if path is None else str(path), "sha256": None}
    if path is not None:
        record["sha256"] = file_sha256(path)
        sidecar = path.with_suffix(".json")
        if sidecar != path and sidecar.is_file():
            record["sidecar_sha256"] = file_sha256(sidecar)
    if demoset is not None:
        record["data_sha256"] = demoset_sha256(demoset)
    return record


def session_dataset_record(session: Any) -> dict:
    """:func:`dataset_record` of a session's dataset, with the ``time_scale`` of a ``.mat`` import."""
    record = dataset_record(dataset_path(session), getattr(session, "loaded_demoset", session.demoset))
    time_scale = float(getattr(session, "time_scale", 1.0))
    if time_scale != 1.0:
        record["time_scale"] = time_scale
    return record
