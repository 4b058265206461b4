"""The static part of ``session.rrd``: the table (or workspace), the frames' glyphs in their own
axes, the tool, the plots' axes, styles; and the default blueprint (layout and camera).

Each frame's glyph is static in ``world/frames/<name>`` and placed by that entity's transform, so
moving a frame logs one small transform, not its shape again.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.recording.rerun_plots import PlotBox, axes, legend
from workbench.recording.scene_spec import SceneSpec
from workbench.tasks.glyph import REFERENCE_EXTENT, TOOL_COLOR, glyph_mesh, glyph_meshes

TABLE_COLOR = (214, 190, 150)
HIDDEN_COLOR = (170, 170, 170)
TRAJECTORY_COLOR = (240, 140, 0)
TICK_COLOR = (120, 70, 0)
DEMO_COLOR = (120, 120, 120, 90)
TUBE_COLOR = (120, 120, 140, 64)  # the workbench's grey flow tube (server/scene.py), see-through
GLYPH_PARTS = ("shape", "outline", "axis", "label")


def default_blueprint(spec: SceneSpec | None = None):
    """The layout a recording opens with: the 3D scene from the workbench's camera | importance,
    precision (2-D plots of the current event), then tabs with the event log, the values at the
    time slider, the observed flags and the model."""
    import rerun.blueprint as rrb

    scene = {}
    plot_bounds = {}
    if spec is not None:
        position, target = spec.camera()
        scene["eye_controls"] = rrb.EyeControls3D(
            position=position, look_target=target, eye_up=(0.0, 0.0, 1.0)
        )
        x_range, y_range = PlotBox(*spec.time_range, 0.0, 1.0).bounds()
        plot_bounds["visual_bounds"] = rrb.VisualBounds2D(x_range=x_range, y_range=y_range)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="Scene", line_grid=False, **scene),
            rrb.Vertical(
                rrb.Spatial2DView(origin="plots/importance", name="Importance per frame (this event)",
                                  **plot_bounds),
                rrb.Spatial2DView(origin="plots/precision", name="Precision log10 |Σ⁻¹| and gate",
                                  **plot_bounds),
                rrb.Tabs(
                    rrb.TextLogView(origin="events", name="Event log"),
                    rrb.TimeSeriesView(origin="cursor", name="At the time slider"),
                    rrb.TimeSeriesView(origin="state/observed", name="Observed flags"),
                    rrb.TextDocumentView(origin="model", name="Model"),
                ),
                row_shares=[2, 2, 1.5],
            ),
            column_shares=[3, 2],
        ),
        # Opens on the event timeline at the last event: the final state, and the curves of that
        # event; switch to `time` to play the broom back along the final reproduction.
        rrb.TimePanel(timeline="event"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def log_static(rr: Any, rec: Any, spec: SceneSpec) -> None:
    """Log what never changes: up axis, table or workspace, glyphs, tool, plot axes, styles."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    (x0, x1), (y0, y1) = spec.workspace
    h = spec.surface_height
    if spec.has_table:
        rec.log(
            "world/table",
            rr.Boxes3D(centers=[[(x0 + x1) / 2, (y0 + y1) / 2, h - 0.01 * spec.size / 1.2]],
                       half_sizes=[[(x1 - x0) / 2, (y1 - y0) / 2, 0.01 * spec.size / 1.2]],
                       colors=TABLE_COLOR, fill_mode="solid"),
            static=True,
        )
    else:
        corners = np.array([[x0, y0, h], [x1, y0, h], [x1, y1, h], [x0, y1, h], [x0, y0, h]])
        rec.log("world/workspace", rr.LineStrips3D([corners], colors=(90, 90, 90)), static=True)
    for name in spec.frame_names:
        _log_glyph(rr, rec, spec, name)
    _log_tool(rr, rec, spec)
    rec.log("world/gmr", rr.LineStrips3D.from_fields(colors=TRAJECTORY_COLOR, radii=0.003),
            static=True)
    rec.log("world/gmr/ticks", rr.LineStrips3D.from_fields(colors=TICK_COLOR, radii=0.0015),
            static=True)
    rec.log("world/tube", rr.Ellipsoids3D.from_fields(colors=TUBE_COLOR, fill_mode="solid"),
            static=True)
    rec.log("world/cursor", rr.Points3D.from_fields(colors=TRAJECTORY_COLOR, radii=0.012),
            static=True)
    _log_plot_axes(rr, rec, spec)
    names = list(spec.frame_names)
    colors = [spec.colors[n] for n in names]
    for path in ("cursor/importance", "state/observed"):
        rec.log(path, rr.SeriesLines(names=names, colors=colors), static=True)
    rec.log("cursor/log10_precision",
            rr.SeriesLines(names="log10 |Σ⁻¹| at the slider", colors=(30, 30, 30)), static=True)


def _log_glyph(rr: Any, rec: Any, spec: SceneSpec, name: str) -> None:
    """A frame's glyph in its own axes (static), from its data (:class:`workbench.tasks.glyph.Glyph`):
    the mesh of its parts, its outline, its axes and its label; coloured by :func:`log_glyph_style`."""
    base = f"world/frames/{name}"
    scale = spec.size / REFERENCE_EXTENT
    glyph = spec.glyphs[name]
    lift = 0.003 * scale
    vertices, faces = glyph_mesh(glyph, scale)
    rec.log(f"{base}/shape", rr.Mesh3D(vertex_positions=vertices, triangle_indices=faces), static=True)
    if glyph.outline:
        rim = np.array(glyph.outline + glyph.outline[:1]) * scale
        rec.log(f"{base}/outline", rr.LineStrips3D([_at(rim, 2 * lift)], radii=0.002 * scale),
                static=True)
    if glyph.axes:
        segments = np.array(glyph.axes) * scale  # (S, 2, 2)
        rec.log(f"{base}/axis",
                rr.Arrows3D(origins=_at(segments[:, 0], 2 * lift),
                            vectors=_at(segments[:, 1] - segments[:, 0], 0.0),
                            radii=0.002 * scale), static=True)
    rec.log(f"{base}/label", rr.Points3D([[0.0, 0.0, glyph.label_height * scale]], radii=0.004 * scale),
            static=True)


def log_glyph_style(rr: Any, rec: Any, spec: SceneSpec, name: str, seen: bool) -> None:
    """A frame's colour and label: its own colour when observed, grey with "(hidden)" when not."""
    base = f"world/frames/{name}"
    color = spec.colors[name] if seen else HIDDEN_COLOR
    glyph = spec.glyphs[name]
    rec.log(f"{base}/shape", rr.Mesh3D.from_fields(albedo_factor=color))
    if glyph.outline:
        rec.log(f"{base}/outline", rr.LineStrips3D.from_fields(colors=[color]))
    if glyph.axes:
        rec.log(f"{base}/axis", rr.Arrows3D.from_fields(colors=[color]))
    label = name if seen else f"{name} (hidden)"
    rec.log(f"{base}/label", rr.Points3D.from_fields(colors=[color], labels=[label]))


def _at(xy: np.ndarray, z: float) -> np.ndarray:
    return np.column_stack([xy, np.full(len(xy), z)]).astype(np.float32)


def _log_tool(rr: Any, rec: Any, spec: SceneSpec) -> None:
    """The tool glyph in ``world/tool`` (placed by that entity's transform): one mesh per colour,
    ``part_0`` .., and the heading tick when the task has a heading (as the workbench draws it)."""
    scale = spec.size / REFERENCE_EXTENT
    for i, (color, vertices, faces) in enumerate(glyph_meshes(spec.tool, TOOL_COLOR, scale)):
        rec.log(f"world/tool/part_{i}", rr.Mesh3D(vertex_positions=vertices, triangle_indices=faces,
                                                  albedo_factor=color), static=True)
    if spec.heading_dim is not None and spec.tool.axes:
        (x0, y0), (x1, y1) = spec.tool.axes[0]
        rec.log("world/tool/heading", rr.LineStrips3D([[[x0 * scale, y0 * scale, 0.0],
                                                        [x1 * scale, y1 * scale, 0.0]]],
                                                      colors=TOOL_COLOR, radii=0.002 * scale),
                static=True)


def _log_plot_axes(rr: Any, rec: Any, spec: SceneSpec) -> None:
    """Styles of the plots' entities (line widths in plot units: seconds), the importance axes."""
    u = (spec.time_range[1] - spec.time_range[0]) / 1000.0
    grid, label = (200, 200, 200), (150, 150, 150)
    box = PlotBox(*spec.time_range, 0.0, 1.0)
    strips, points, labels = axes(box, "importance")
    rec.log("plots/importance/axes", rr.LineStrips2D(strips, colors=grid, radii=u, draw_order=0.0),
            static=True)
    rec.log("plots/importance/axes/labels",
            rr.Points2D(points, labels=labels, radii=u, colors=label), static=True)
    rec.log("plots/precision/axes", rr.LineStrips2D.from_fields(colors=grid, radii=u,
                                                               draw_order=0.0), static=True)
    rec.log("plots/precision/axes/labels", rr.Points2D.from_fields(radii=u, colors=label),
            static=True)
    rec.log("plots/importance/curves", rr.LineStrips2D.from_fields(radii=3 * u, draw_order=2.0),
            static=True)
    names = list(spec.frame_names)
    rec.log("plots/importance/legend", rr.Points2D(
        legend(box, len(names)), labels=names, colors=[spec.colors[n] for n in names], radii=4 * u,
        show_labels=True), static=True)
    rec.log("plots/precision/curve",
            rr.LineStrips2D.from_fields(colors=(30, 30, 30), radii=3 * u, draw_order=2.0),
            static=True)
    rec.log("plots/precision/threshold",
            rr.LineStrips2D.from_fields(colors=(200, 0, 0), radii=2 * u, draw_order=1.5),
            static=True)
    rec.log("plots/precision/threshold/label",
            rr.Points2D.from_fields(colors=(200, 0, 0), radii=u, show_labels=True), static=True)
    rec.log("plots/precision/gated",
            rr.LineStrips2D.from_fields(colors=(200, 0, 0, 120), radii=12 * u, draw_order=1.0),
            static=True)
    for path in ("plots/importance/slider", "plots/precision/slider"):
        rec.log(path, rr.LineStrips2D.from_fields(colors=TRAJECTORY_COLOR, radii=2 * u,
                                                  draw_order=3.0), static=True)
