"""How a frame is drawn, as data the task gives: a :class:`Glyph` is a few solid parts (boxes,
flat ellipses, cylinders) in the frame's own axes, the outline shown while the frame is not
observed, the frame's axis segments and where its label sits. Both renderers (the viser scene and
the rerun recording) draw any glyph from :func:`glyph_mesh`, :attr:`Glyph.outline` and
:attr:`Glyph.axes`, so a new task's shapes need nothing outside ``workbench/tasks/``. The tool (what
the reproduction moves: the dust task's broom) is a glyph too (:attr:`Task.tool
<workbench.tasks.task.Task>`); its parts may carry their own colours and turns
(:func:`glyph_meshes`), and its first axis is the heading tick.

Sizes are in the task's units at a workspace of :data:`REFERENCE_EXTENT`; the renderers multiply
them by the workspace's larger side over that extent (a ten times larger workspace gets ten times
larger glyphs). The frame's colour is its :attr:`FrameSpec.color <workbench.tasks.task.FrameSpec>`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "NAMED_GLYPHS", "PART_KINDS", "REFERENCE_EXTENT", "TOOL_COLOR", "Glyph", "Part", "broom_glyph",
    "ellipse_glyph", "glyph_from_json", "glyph_mesh", "glyph_meshes", "glyph_to_json", "marker_glyph",
    "plain_glyph", "puck_glyph", "tray_glyph",
]

REFERENCE_EXTENT = 1.2
"""The workspace side (task units) at which glyph sizes are drawn as given."""
PART_KINDS = ("box", "ellipse", "cylinder", "sphere")
"""``box``: ``size`` = extents (x, y, z); ``ellipse``: a flat disc, ``size`` = semi-axes (a, b, 0);
``cylinder``: upright, ``size`` = (radius, radius, height); ``sphere``: an ellipsoid, ``size`` =
semi-axes (a, b, c). ``center`` is the part's centre."""
N_ROUND = 40
"""Segments of an ellipse's or a cylinder's rim."""
TOOL_COLOR = (20, 20, 20)
"""The colour of a tool's part that has none of its own (and of its heading tick)."""
N_SPHERE = (8, 16)
"""Rings and segments of a sphere."""


@dataclass(frozen=True)
class Part:
    """One solid part of a glyph, in the frame's own axes (see :data:`PART_KINDS`).

    ``rotation`` turns the part about its centre: ``(roll, pitch, yaw)`` in radians, extrinsic
    x-y-z (scipy's ``"xyz"``). ``color`` (RGB) is the part's own colour; None takes the frame's.
    """

    kind: str
    size: tuple[float, float, float]
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: tuple[int, int, int] | None = None

    def __post_init__(self) -> None:
        if self.kind not in PART_KINDS:
            raise ValueError(f"glyph part: kind must be one of {PART_KINDS}, got {self.kind!r}")
        if self.color is not None and (
            len(self.color) != 3 or not all(0 <= int(c) <= 255 for c in self.color)
        ):
            raise ValueError(f"glyph part: color must be three integers 0..255, got {self.color!r}")
        for what, value in (("size", self.size), ("center", self.center), ("rotation", self.rotation)):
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


def broom_glyph() -> Glyph:
    """The dust task's broom: a head on the floor and a handle leaning back over -x."""
    return Glyph("broom", (
        Part("box", (0.025, 0.12, 0.02), color=(150, 90, 40)),
        Part("box", (0.012, 0.012, 0.45), (-0.11, 0.0, 0.2), rotation=(0.0, -0.5, 0.0), color=(120, 80, 40)),
    ))


def marker_glyph(radius: float = 0.018, tick: float = 0.06) -> Glyph:
    """A dark sphere resting on the tool's point, with a heading tick along x (any task's tool
    without its own glyph)."""
    return Glyph(
        "marker", (Part("sphere", (radius,) * 3, (0.0, 0.0, radius), color=TOOL_COLOR),),
        axes=(((0.0, 0.0), (tick, 0.0)),),
    )


NAMED_GLYPHS: dict[str, Glyph] = {
    "frame": plain_glyph(),
    "broom": broom_glyph(),
    "marker": marker_glyph(),
    "robot_base": puck_glyph("robot_base", 0.05, 0.03),
    "dust_pan": tray_glyph("dust_pan", 0.16, 0.20, 0.05, 0.006),
    "dust_area": ellipse_glyph("dust_area", 0.07, 0.035),
}
"""Glyphs by the names files written before glyphs were data used (``"glyph": "dust_pan"``,
``"tool": "broom"``)."""


# -- the triangles of a glyph ----------------------------------------------------------------------

_BOX_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.5
_BOX_QUADS = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))
_BOX_FACES = np.array([t for a, b, c, d in _BOX_QUADS for t in ((a, b, c), (a, c, d))])


def _sphere_mesh(semi_axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A UV ellipsoid about the origin: poles first and last, ``rings - 1`` rings between."""
    rings, segments = N_SPHERE
    polar = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    azimuth = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.stack(np.meshgrid(polar, azimuth, indexing="ij"), axis=-1).reshape(-1, 2)
    unit = np.column_stack([
        np.sin(ring[:, 0]) * np.cos(ring[:, 1]), np.sin(ring[:, 0]) * np.sin(ring[:, 1]), np.cos(ring[:, 0]),
    ])
    vertices = np.vstack([[0.0, 0.0, 1.0], unit, [0.0, 0.0, -1.0]]) * semi_axes
    j = np.arange(segments)
    nxt = (j + 1) % segments
    bottom = len(vertices) - 1
    faces = [np.column_stack([np.zeros(segments, int), 1 + j, 1 + nxt])]
    for r in range(rings - 2):
        a, b = 1 + r * segments, 1 + (r + 1) * segments
        faces += [np.column_stack([a + j, b + j, b + nxt]), np.column_stack([a + j, b + nxt, a + nxt])]
    last = 1 + (rings - 2) * segments
    faces.append(np.column_stack([np.full(segments, bottom), last + nxt, last + j]))
    return vertices, np.vstack(faces)


def _part_mesh(part: Part) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = _part_shape(part)
    if any(part.rotation):
        centre = np.asarray(part.center, float)
        turn = Rotation.from_euler("xyz", part.rotation).as_matrix()
        vertices = (vertices - centre) @ turn.T + centre
    return vertices, faces


def _part_shape(part: Part) -> tuple[np.ndarray, np.ndarray]:
    centre, size = np.asarray(part.center, float), np.asarray(part.size, float)
    if part.kind == "box":
        return centre + _BOX_CORNERS * size, _BOX_FACES.copy()
    if part.kind == "sphere":
        vertices, faces = _sphere_mesh(size)
        return vertices + centre, faces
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
    return _mesh_of(glyph.parts, scale)


def glyph_meshes(
    glyph: Glyph, color: tuple[int, int, int], scale: float = 1.0
) -> list[tuple[tuple[int, int, int], np.ndarray, np.ndarray]]:
    """The glyph's solid parts as one mesh per colour, in the order the colours first appear:
    ``[(rgb, vertices (V, 3) float32, faces (F, 3) int32), ...]``; a part without its own colour
    takes ``color``."""
    by_color: dict[tuple[int, int, int], list[Part]] = {}
    for part in glyph.parts:
        key = tuple(int(c) for c in (part.color if part.color is not None else color))
        by_color.setdefault(key, []).append(part)
    return [(rgb, *_mesh_of(parts, scale)) for rgb, parts in by_color.items()]


def _mesh_of(parts: tuple[Part, ...] | list[Part], scale: float) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces, offset = [], [], 0
    for part in parts:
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
        "parts": [_part_to_json(p) for p in glyph.parts],
        "outline": [list(p) for p in glyph.outline],
        "axes": [[list(p) for p in seg] for seg in glyph.axes],
        "label_height": glyph.label_height,
    }


def _part_to_json(part: Part) -> dict:
    value = {"kind": part.kind, "size": list(part.size), "center": list(part.center)}
    if any(part.rotation):
        value["rotation"] = list(part.rotation)
    if part.color is not None:
        value["color"] = [int(c) for c in part.color]
    return value


def _part_from_json(value: Mapping) -> Part:
    color = value.get("color")
    return Part(
        str(value["kind"]), tuple(float(v) for v in value["size"]),
        tuple(float(v) for v in value.get("center", (0.0, 0.0, 0.0))),
        tuple(float(v) for v in value.get("rotation", (0.0, 0.0, 0.0))),
        None if color is None else tuple(int(c) for c in color),
    )


def glyph_from_json(value: str | Mapping) -> Glyph:
    """Inverse of :func:`glyph_to_json`; a name (older files) is one of :data:`NAMED_GLYPHS`."""
    if isinstance(value, str):
        if value not in NAMED_GLYPHS:
            raise ValueError(f"glyph must be one of {tuple(NAMED_GLYPHS)} or a description, got {value!r}")
        return NAMED_GLYPHS[value]
    try:
        return Glyph(
            name=str(value["name"]),
            parts=tuple(_part_from_json(p) for p in value["parts"]),
            outline=tuple(tuple(p) for p in value.get("outline", ())),
            axes=tuple(tuple(tuple(p) for p in seg) for seg in value.get("axes", ())),
            label_height=float(value.get("label_height", 0.08)),
        )
    except (KeyError, TypeError) as error:
        raise ValueError(
            f"glyph: a description needs name, parts (kind, size), got {value!r} ({error})"
        ) from None
