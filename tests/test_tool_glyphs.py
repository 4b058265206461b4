"""The tool is a glyph the task gives (the dust task's broom, a marker elsewhere): parts with
their own colours and turns, a sphere kind, files that keep it, and both renderers drawing it from
the data. Expected values are worked out by hand from the part descriptions."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh
from _rrd import static_components
from _two_frames import two_frame_demos
from test_server import Connection, running_app

from workbench import recording
from workbench.io import load_dataset, save_dataset
from workbench.session import Session
from workbench.tasks.demoset import DemoSet
from workbench.tasks.dust import TASK as DUST
from workbench.tasks.glyph import (
    Glyph,
    Part,
    broom_glyph,
    glyph_from_json,
    glyph_mesh,
    glyph_meshes,
    glyph_to_json,
    marker_glyph,
)
from workbench.tasks.planar import with_task
from workbench.tasks.task_json import task_from_json, task_to_json

KETTLE = Glyph("kettle", (
    Part("sphere", (0.04, 0.03, 0.02), (0.0, 0.0, 0.02), color=(200, 30, 30)),
    Part("box", (0.01, 0.01, 0.08), (0.0, 0.0, 0.06), rotation=(math.pi / 2, 0.0, 0.0)),
), axes=(((0.0, 0.0), (0.07, 0.0)),))


def test_a_sphere_part_is_a_closed_ellipsoid_with_outward_faces():
    vertices, faces = glyph_mesh(Glyph("egg", (Part("sphere", (0.04, 0.03, 0.02), (0.1, 0.0, 0.02)),)))
    local = (vertices - np.array([0.1, 0.0, 0.02])) / np.array([0.04, 0.03, 0.02])
    np.testing.assert_allclose(np.linalg.norm(local, axis=1), 1.0, atol=1e-6)  # on the ellipsoid
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    ellipsoid = 4.0 / 3.0 * math.pi * 0.04 * 0.03 * 0.02
    assert 0.85 * ellipsoid < mesh.volume < ellipsoid  # inscribed, so a little smaller; positive: outward


def test_a_turned_part_turns_about_its_centre():
    """The broom's handle: a 0.012 x 0.012 x 0.45 box centred at (-0.11, 0, 0.2), pitched by
    -0.5 rad. A corner (x, y, z) goes to (x cos p + z sin p, y, -x sin p + z cos p) about the
    centre, so the top is at 0.2 + 0.006 sin 0.5 + 0.225 cos 0.5 and leans back to
    -0.11 - 0.006 cos 0.5 - 0.225 sin 0.5."""
    handle = Glyph("handle", (broom_glyph().parts[1],))
    vertices, _ = glyph_mesh(handle)
    top = 0.2 + 0.006 * math.sin(0.5) + 0.225 * math.cos(0.5)
    back = -0.11 - 0.006 * math.cos(0.5) - 0.225 * math.sin(0.5)
    assert vertices[:, 2].max() == pytest.approx(top, abs=1e-6)
    assert vertices[:, 0].min() == pytest.approx(back, abs=1e-6)
    # the same as the quaternion (cos -0.25, 0, sin -0.25, 0) the broom was drawn with before
    w, y = math.cos(-0.25), math.sin(-0.25)
    rotation = np.array([[1 - 2 * y * y, 0, 2 * w * y], [0, 1, 0], [-2 * w * y, 0, 1 - 2 * y * y]])
    corners = np.array([[sx * 0.006, sy * 0.006, sz * 0.225] for sx in (-1, 1) for sy in (-1, 1)
                        for sz in (-1, 1)])
    expected = corners @ rotation.T + np.array([-0.11, 0.0, 0.2])
    np.testing.assert_allclose(np.sort(vertices, axis=0), np.sort(expected, axis=0), atol=1e-6)


def test_parts_are_grouped_by_colour_and_uncoloured_ones_take_the_given_colour():
    meshes = glyph_meshes(KETTLE, (1, 2, 3), scale=2.0)
    assert [rgb for rgb, _, _ in meshes] == [(200, 30, 30), (1, 2, 3)]
    sphere, box = meshes[0][1], meshes[1][1]
    assert sphere[:, 2].max() == pytest.approx(2.0 * 0.04, abs=1e-6)  # (centre 0.02 + 0.02) x 2
    # the box stands along z, rolled by 90 deg about x it lies along y: 0.08 long, scaled by 2
    assert np.ptp(box[:, 1]) == pytest.approx(0.16, abs=1e-6)
    assert np.ptp(box[:, 2]) == pytest.approx(0.02, abs=1e-6)


def test_tool_glyphs_survive_json_and_old_names_still_read():
    assert glyph_from_json(glyph_to_json(KETTLE)) == KETTLE
    assert glyph_from_json("broom") == broom_glyph() and glyph_from_json("marker") == marker_glyph()
    assert DUST.tool == broom_glyph()
    old = task_to_json(DUST)
    old["tool"] = "broom"  # a file written when the tool was a name
    assert task_from_json(old).tool == broom_glyph()
    with pytest.raises(ValueError, match="tool must be a Glyph or one of"):
        dataclasses.replace(DUST, tool="mop")
    with pytest.raises(ValueError, match="color must be three integers"):
        Part("box", (1.0, 1.0, 1.0), color=(0, 0, 300))
    with pytest.raises(ValueError, match="rotation must be three finite numbers"):
        Part("box", (1.0, 1.0, 1.0), rotation=(0.0, math.nan, 0.0))


@pytest.fixture(scope="module")
def kettle_set(tmp_path_factory):
    """A planar set with a heading output whose task's tool is the kettle."""
    demos = []
    for demo in two_frame_demos(seed=3):
        heading = np.linspace(0.0, 1.0, len(demo.data))[:, None]
        data = np.column_stack([demo.data, heading])
        pad = lambda a: np.pad(a, [(0, 0)] * (a.ndim - 2) + [(0, 1), (0, 1)])  # noqa: E731
        A = pad(demo.A)
        A[..., -1, -1] = 1.0
        b = np.pad(demo.b, [(0, 0), (0, 0), (0, 1)])
        b[..., -1] = np.arctan2(demo.A[..., 2, 1], demo.A[..., 1, 1])  # the heading turns with the frame
        demos.append(dataclasses.replace(demo, data=data, A=A, b=b))
    demoset = with_task(DemoSet(demos, ("start", "end"), ("x", "y", "yaw"), ("m", "m", "rad")))
    assert demoset.task.heading_dim == 2
    task = dataclasses.replace(demoset.task, tool=KETTLE)
    folder = tmp_path_factory.mktemp("kettle")
    return save_dataset(folder / "kettle.npz", dataclasses.replace(demoset, task=task))


def test_both_renderers_draw_the_tool_from_the_task(kettle_set, tmp_path):
    task = load_dataset(kettle_set).task
    assert task.tool == KETTLE
    scale = max(np.ptp(task.workspace[0]), np.ptp(task.workspace[1])) / 1.2
    with running_app(make_session=lambda: Session(dataset=kettle_set, n_components=3)) as app:
        conn = Connection(app)
        try:
            wanted = {"/tool/part_0", "/tool/part_1", "/tool/heading"}
            assert conn.client.wait_for(lambda: wanted <= {m.get("name") for m in conn.client.messages()})
            colours = {m["name"]: m["props"]["color"] for m in conn.client.messages()
                       if m.get("name") in wanted and "color" in m.get("props", {})}
            assert tuple(colours["/tool/part_0"]) == (200, 30, 30)
        finally:
            conn.close()
    session = Session(dataset=kettle_set, n_components=3)
    folder = recording.record(session, tmp_path / "sessions")
    recording.stop_recording(folder)
    static = static_components(folder / "session.rrd")
    sphere = np.array(static[("/world/tool/part_0", "Mesh3D:vertex_positions")])
    assert sphere[:, 0].max() == pytest.approx(0.04 * scale, rel=1e-5)
    (tick,) = static[("/world/tool/heading", "LineStrips3D:strips")]
    np.testing.assert_allclose(np.array(tick)[:, 0], [0.0, 0.07 * scale], atol=1e-6)
