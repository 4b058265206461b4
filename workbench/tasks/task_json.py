"""Task descriptions as JSON (the dataset sidecar's ``"task"``): planar and spatial tasks.

A spatial task (``"kind": "spatial"``, :class:`workbench.tasks.spatial.SpatialTask`) has the planar
fields plus ``"height_range"``, and its ``"default_poses"`` are ``(x, y, z, qw, qx, qy, qz)``. A
description without ``"kind": "spatial"`` is read as a planar :class:`~workbench.tasks.task.Task`,
so every file written before spatial tasks existed loads as before.
"""

from __future__ import annotations

from collections.abc import Mapping

from workbench.tasks.glyph import glyph_from_json, glyph_to_json
from workbench.tasks.task import DEFAULT_N_COMPONENTS, FrameSpec, Task

__all__ = ["task_from_json", "task_to_json"]


def task_to_json(task: Task) -> dict:
    """A JSON-serialisable description of ``task``."""
    value = {
        "kind": task.kind,
        "name": task.name,
        "frames": [
            {
                "name": f.name,
                "color": list(f.color),
                "movable": f.movable,
                "glyph": glyph_to_json(f.glyph),
                "symmetry_period": f.symmetry_period,
                "shape": None if f.shape is None else [list(row) for row in f.shape],
                "offset": None if f.offset is None else list(f.offset),
            }
            for f in task.frames
        ],
        "output_names": list(task.output_names),
        "output_units": list(task.output_units),
        "position_dims": list(task.position_dims),
        "heading_dim": task.heading_dim,
        "workspace": [list(task.workspace[0]), list(task.workspace[1])],
        "surface_height": task.surface_height,
        "has_table": task.has_table,
        "time_range": list(task.time_range),
        "n_steps": task.n_steps,
        "default_poses": {n: list(p) for n, p in task.default_poses.items()},
        "tool": glyph_to_json(task.tool),
        "default_n_components": task.default_n_components,
        "focus_frame": task.focus_frame,
    }
    height_range = getattr(task, "height_range", None)
    if height_range is not None:
        value["height_range"] = list(height_range)
    return value


def _frame(f: Mapping) -> FrameSpec:
    return FrameSpec(
        name=str(f["name"]),
        color=tuple(int(c) for c in f["color"]),
        movable=bool(f["movable"]),
        glyph=glyph_from_json(f["glyph"]),
        symmetry_period=float(f["symmetry_period"]),
        shape=None if f.get("shape") is None else tuple(tuple(float(v) for v in r) for r in f["shape"]),
        offset=None if f.get("offset") is None else tuple(float(v) for v in f["offset"]),
    )


def task_from_json(value: Mapping) -> Task:
    """Inverse of :func:`task_to_json`; ``ValueError`` saying which field is wrong."""
    from workbench.tasks.spatial import SPATIAL_KIND, SpatialTask

    try:
        (x0, x1), (y0, y1) = value["workspace"]
        t0, t1 = value["time_range"]
        heading = value.get("heading_dim")
        fields = dict(
            kind=str(value["kind"]),
            name=str(value.get("name", "")),
            frames=tuple(_frame(f) for f in value["frames"]),
            output_names=tuple(str(n) for n in value["output_names"]),
            output_units=tuple(str(u) for u in value["output_units"]),
            position_dims=tuple(int(i) for i in value["position_dims"]),
            heading_dim=None if heading is None else int(heading),
            workspace=((float(x0), float(x1)), (float(y0), float(y1))),
            surface_height=float(value["surface_height"]),
            has_table=bool(value["has_table"]),
            time_range=(float(t0), float(t1)),
            n_steps=int(value["n_steps"]),
            default_poses={str(n): tuple(float(v) for v in p) for n, p in value["default_poses"].items()},
            tool=glyph_from_json(value.get("tool", "marker")),
            default_n_components=int(value.get("default_n_components", DEFAULT_N_COMPONENTS)),
            focus_frame=str(value.get("focus_frame", "")),
        )
        if fields["kind"] == SPATIAL_KIND:
            z0, z1 = value["height_range"]
            return SpatialTask(**fields, height_range=(float(z0), float(z1)))
        return Task(**fields)
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"task description: missing or malformed field ({error!r})") from None
