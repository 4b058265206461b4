"""Reading a recording's ``.rrd`` in tests, with rerun's own reader."""

from __future__ import annotations

import os

from rerun.chunk import RrdReader


def static_components(path: str | os.PathLike) -> dict[tuple[str, str], object]:
    """The first value of every static component of the recording at ``path``, by
    ``(entity path, column name)``, e.g. ``("/world/tool/part_0", "Mesh3D:vertex_positions")``."""
    reader = RrdReader(path)
    static: dict[tuple[str, str], object] = {}
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        if chunk.is_static:
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                static[(chunk.entity_path, name)] = batch.column(name).to_pylist()[0]
    return static
