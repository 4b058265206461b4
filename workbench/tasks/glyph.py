"""How a frame is drawn, as data the task gives: a :class:`Glyph` is a few solid parts (boxes,
flat ellipses, cylinders) in the frame's own axes, the outline shown while the frame is not
observed, the frame's axis segments and where its label sits. Both renderers (the viser scene and
the rerun recording) draw any glyph from :func:`glyph_mesh`, :attr:`Glyph.outline` and
:attr:`Glyph.axes`, so a new task's shapes need nothing outside ``workbench/tasks/``.

Sizes are in the task's units at a workspace of :data:`REFERENCE_EXTENT`; the renderers multiply
them by the workspace's larger side over that extent (a ten times larger workspace gets ten times
larger glyphs). The frame's colour is its :attr:`FrameSpec.color <workbench.tasks.task.FrameSpec>`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = [
    "NAMED_GLYPHS", "PART_KINDS", "REFERENCE_EXTENT", "Glyph", "Part", "ellipse_glyph", "glyph_from_json",
    "glyph_mesh", "glyph_to_json", "plain_glyph", "puck_glyph", "tray_glyph",
]

REFERENCE_EXTENT = 1.2
"""The workspace side (task units) at which glyph sizes are drawn as given."""
PART_KINDS = ("box", "ellipse", "cylinder")
"""``box``: ``size`` = extents (x, y, z); ``ellipse``: a flat disc, ``size`` = semi-axes (a, b, 0);
``cylinder``: upright, ``size`` = (radius, radius, height). ``center`` is the part's centre."""
N_ROUND = 40
"""Segments of an ellipse's or a cylinder's rim."""


@dataclass(frozen=True)
class Part:
    """One solid part of a glyph, in the frame's own axes (see :data:`PART_KINDS`)."""

    kind: str
    size: tuple[float, float, float]
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in PART_KINDS:
            raise ValueError(f"glyph part: kind must be one of {PART_KINDS}, got {self.kind!r}")
        for what, value in (("size", self.size), ("center", self.center)):
            if len(value) != 3 or not all(math.isfinite(float(v)) for v in value):
                raise ValueError(f"glyph part: {what} must be three finite numbers, got {value!r}")
        if any(float(v) < 0 for v in self.size):
            raise ValueError(f"glyph part: size must not be negative, got {self.size!r}")


@dataclass(frozen=True)
class Glyph:
    """How one frame is drawn.

    Attributes
    ----------
    name : str
        What the shape is, for people and files (``"dust_area"``, ``"frame"``).
    parts : tuple of Part
        The solid shape (faded while the frame is not observed).
    outline : ((x, y), ...)
        A closed polygon in the frame's plane, drawn dashed while the frame is not observed.
    axes : (((x0, y0), (x1, y1)), ...)
        Line segments in the frame's plane; the first is the frame's principal (x) axis.
    label_height : float
        Height of the frame's label above its origin.
    """

    name: str
    parts: tuple[Part, ...]
    outline: tuple[tuple[float, float], ...] = ()
    axes: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = ()
    label_height: float = 0.08

    def __post_init__(self) -> None:
        object.__setattr__(self, "parts", tuple(self.parts))
        object.__setattr__(self, "outline", tuple(tuple(float(v) for v in p) for p in self.outline))
        object.__setattr__(
            self, "axes", tuple(tuple(tuple(float(v) for v in p) for p in seg) for seg in self.axes)
        )
        if not self.parts:
            raise ValueError(f"glyph {self.name!r}: needs at least one part")
        if self.outline and (len(self.outline) < 3 or any(len(p) != 2 for p in self.outline)):
            raise ValueError(f"glyph {self.name!r}: outline must be three or more (x, y) points")
        if any(len(seg) != 2 or any(len(p) != 2 for p in seg) for seg in self.axes):
            raise ValueError(f"glyph {self.name!r}: each axis is two (x, y) points")
        numbers = [v for p in self.outline for v in p] + [v for s in self.axes for p in s for v in p]
        if not all(math.isfinite(v) for v in numbers + [float(self.label_height)]):
            raise ValueError(f"glyph {self.name!r}: outline, axes and label height must be finite")


def ellipse_points(a: float, b: float, n: int = N_ROUND) -> np.ndarray:
    """``(n, 2)`` points of the ellipse with semi-axes ``a`` (along x) and ``b``."""
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([a * np.cos(theta), b * np.sin(theta)])


def ellipse_glyph(name: str, a: float, b: float, axis_factor: float = 1.6) -> Glyph:
    """A flat ellipse with semi-axes ``a`` (along x) and ``b`` and its principal axis drawn
    ``axis_factor * a`` each way (the dust task's dust areas)."""
    return Glyph(
        name, (Part("ellipse", (a, b, 0.0), (0.0, 0.0, 0.002)),),
        outline=tuple(map(tuple, ellipse_points(a, b))),
        axes=(((-axis_factor * a, 0.0), (axis_factor * a, 0.0)),),
    )


def tray_glyph(name: str, length: float, width: float, height: float, wall: float) -> Glyph:
    """A tray open towards -x with its lip at the origin: a floor, a back wall at +x and two side
    walls (the dust task's dust pan)."""
    parts = (
        Part("box", (length, width, wall), (length / 2, 0.0, wall / 2)),
        Part("box", (wall, width, height), (length, 0.0, height / 2)),
        Part("box", (length, wall, height), (length / 2, -width / 2, height / 2)),
        Part("box", (length, wall, height), (length / 2, width / 2, height / 2)),
    )
    outline = ((0.0, -width / 2), (length, -width / 2), (length, width / 2), (0.0, width / 2))
    return Glyph(name, parts, outline=outline, axes=(((-length, 0.0), (length, 0.0)),))


def puck_glyph(name: str, radius: float, height: float) -> Glyph:
    """An upright cylinder standing on the frame's origin, no axis (the dust task's robot base)."""
    return Glyph(
        name, (Part("cylinder", (radius, radius, height), (0.0, 0.0, height / 2)),),
        label_height=height + 0.04,
    )


def plain_glyph(radius: float = 0.025, x_axis: float = 0.11, y_axis: float = 0.06) -> Glyph:
    """A small disc with its x axis (long) and y axis (short): any frame without its own glyph."""
    return Glyph(
        "frame", (Part("ellipse", (radius, radius, 0.0), (0.0, 0.0, 0.002)),),
        outline=tuple(map(tuple, ellipse_points(1.6 * radius, 1.6 * radius))),
        axes=(((0.0, 0.0), (x_axis, 0.0)), ((0.0, 0.0), (0.0, y_axis))),
    )


NAMED_GLYPHS: dict[str, Glyph] = {
    "frame": plain_glyph(),
    "robot_base": puck_glyph("robot_base", 0.05, 0.03),
    "dust_pan": tray_glyph("dust_pan", 0.16, 0.20, 0.05, 0.006),
    "dust_area": ellipse_glyph("dust_area", 0.07, 0.035),
}
"""Glyphs by the names files written before glyphs were data used (``"glyph": "dust_pan"``)."""


# -- the triangles of a glyph ----------------------------------------------------------------------

_BOX_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.5
_BOX_QUADS = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))
_BOX_FACES = np.array([t for a, b, c, d in _BOX_QUADS for t in ((a, b, c), (a, c, d))])


def _part_mesh(part: Part) -> tuple[np.ndarray, np.ndarray]:
    centre, size = np.asarray(part.center, float), np.asarray(part.size, float)
    if part.kind == "box":
        return centre + _BOX_CORNERS * size, _BOX_FACES.copy()
    rim = ellipse_points(size[0], size[1])
    i = np.arange(N_ROUND)
    nxt = (i + 1) % N_ROUND
    if part.kind == "ellipse":
        vertices = np.vstack([[0.0, 0.0], rim])
        faces = np.column_stack([np.zeros(N_ROUND, int), 1 + i, 1 + nxt])
        return np.column_stack([vertices, np.zeros(len(vertices))]) + centre, faces
    half = size[2] / 2  # a cylinder: bottom rim 0..n-1, top rim n..2n-1, bottom and top centres
    vertices = np.vstack([
        np.column_stack([rim, np.full(N_ROUND, -half)]), np.column_stack([rim, np.full(N_ROUND, half)]),
        [[0.0, 0.0, -half], [0.0, 0.0, half]],
    ]) + centre
    bottom, top = 2 * N_ROUND, 2 * N_ROUND + 1
    faces = np.vstack([
        np.column_stack([i, nxt, N_ROUND + nxt]), np.column_stack([i, N_ROUND + nxt, N_ROUND + i]),
        np.column_stack([np.full(N_ROUND, bottom), nxt, i]),
        np.column_stack([np.full(N_ROUND, top), N_ROUND + i, N_ROUND + nxt]),
    ])
    return vertices, faces


def glyph_mesh(glyph: Glyph, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The glyph's solid parts as one triangle mesh: ``vertices (V, 3)`` (float32, times
    ``scale``) and ``faces (F, 3)`` (int32)."""
    vertices, faces, offset = [], [], 0
    for part in glyph.parts:
        v, f = _part_mesh(part)
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return (np.concatenate(vertices) * scale).astype(np.float32), np.concatenate(faces).astype(np.int32)


# -- files -----------------------------------------------------------------------------------------


def glyph_to_json(glyph: Glyph) -> dict:
    """A JSON-serialisable description of ``glyph``."""
    return {
        "name": glyph.name,
        "parts": [{"kind": p.kind, "size": list(p.size), "center": list(p.center)} for p in glyph.parts],
        "outline": [list(p) for p in glyph.outline],
        "axes": [[list(p) for p in seg] for seg in glyph.axes],
        "label_height": glyph.label_height,
    }


def glyph_from_json(value: str | Mapping) -> Glyph:
    """Inverse of :func:`glyph_to_json`; a name (older files) is one of :data:`NAMED_GLYPHS`."""
    if isinstance(value, str):
        if value not in NAMED_GLYPHS:
            raise ValueError(f"glyph must be one of {tuple(NAMED_GLYPHS)} or a description, got {value!r}")
        return NAMED_GLYPHS[value]
    try:
        return Glyph(
            name=str(value["name"]),
            parts=tuple(
                Part(str(p["kind"]), tuple(float(v) for v in p["size"]),
                     tuple(float(v) for v in p.get("center", (0.0, 0.0, 0.0))))
                for p in value["parts"]
            ),
            outline=tuple(tuple(p) for p in value.get("outline", ())),
            axes=tuple(tuple(tuple(p) for p in seg) for seg in value.get("axes", ())),
            label_height=float(value.get("label_height", 0.08)),
        )
    except (KeyError, TypeError) as error:
        raise ValueError(
            f"glyph: a description needs name, parts (kind, size), got {value!r} ({error})"
        ) from None
