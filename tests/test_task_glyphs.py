"""A task defined only by its description (here: a small planar pick and place with a block and a
bin, glyphs given as data) is drawn by both renderers, the viser scene and the rerun recording,
from its glyph data; nothing outside ``workbench/tasks/`` knows the task."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _rrd import static_components
from _two_frames import two_frame_demos
from test_server import Connection, running_app

from workbench import recording
from workbench.io import load_dataset, save_dataset
from workbench.session import Session
from workbench.tasks.demoset import DemoSet
from workbench.tasks.glyph import Glyph, Part
from workbench.tasks.planar import with_task

BIN = Glyph(
    "bin", (Part("box", (0.2, 0.1, 0.05), (0.0, 0.0, 0.025)),),
    outline=((-0.1, -0.05), (0.1, -0.05), (0.1, 0.05), (-0.1, 0.05)),
    axes=(((-0.15, 0.0), (0.15, 0.0)),),
    label_height=0.1,
)
BLOCK = Glyph(
    "block", (Part("cylinder", (0.03, 0.03, 0.06), (0.0, 0.0, 0.03)),),
    outline=((-0.04, -0.04), (0.04, -0.04), (0.04, 0.04), (-0.04, 0.04)),
    axes=(((0.0, 0.0), (0.05, 0.0)),),
)


@pytest.fixture(scope="module")
def path(tmp_path_factory):
    """A pick-and-place dataset whose sidecar carries the task with its block and bin glyphs."""
    demoset = with_task(DemoSet(two_frame_demos(seed=3), ("block", "bin"), ("x", "y"), ("m", "m")))
    glyphs = {"block": BLOCK, "bin": BIN}
    frames = tuple(dataclasses.replace(f, glyph=glyphs[f.name]) for f in demoset.task.frames)
    task = dataclasses.replace(demoset.task, frames=frames, name="pick and place", focus_frame="bin")
    return save_dataset(tmp_path_factory.mktemp("pick") / "pick.npz", dataclasses.replace(demoset, task=task))


def scale_of(task) -> float:
    """Glyph sizes are given at a 1.2-unit workspace and scaled by the workspace's larger side."""
    (x0, x1), (y0, y1) = task.workspace
    return max(x1 - x0, y1 - y0) / 1.2


def test_the_glyphs_survive_the_dataset_file(path):
    task = load_dataset(path).task
    assert task.frame("bin").glyph == BIN and task.frame("block").glyph == BLOCK
    assert task.focus_frame == "bin"


def test_the_viser_scene_draws_the_glyph_data(path):
    with running_app(make_session=lambda: Session(dataset=path, n_components=3)) as app:
        conn = Connection(app)
        try:
            scene, task = conn.view.scene, conn.session.task
            s = scale_of(task)
            bin_vertices = np.asarray(scene.shapes["bin"].vertices)
            np.testing.assert_allclose(bin_vertices.min(0), np.array([-0.1, -0.05, 0.0]) * s, atol=1e-6)
            np.testing.assert_allclose(bin_vertices.max(0), np.array([0.1, 0.05, 0.05]) * s, atol=1e-6)
            block = np.asarray(scene.shapes["block"].vertices)
            assert np.hypot(block[:, 0], block[:, 1]).max() == pytest.approx(0.03 * s, rel=1e-5)
            assert block[:, 2].min() == pytest.approx(0.0, abs=1e-6)
            assert block[:, 2].max() == pytest.approx(0.06 * s, rel=1e-5)
            # The dashed outline (shown when not observed) lies on the bin's rectangle.
            dashes = np.asarray(scene.outlines["bin"].points).reshape(-1, 3)
            on_edge = np.isclose(np.abs(dashes[:, 0]), 0.1 * s, atol=1e-6) | np.isclose(
                np.abs(dashes[:, 1]), 0.05 * s, atol=1e-6
            )
            assert on_edge.all() and not scene.outlines["bin"].visible
            # Under its gizmo, a frame's axis is drawn behind its origin only: -0.15 .. 0.
            (axis,) = np.asarray(scene.axes["bin"].points)
            np.testing.assert_allclose(axis[:, :2], np.array([[-0.15, 0.0], [0.0, 0.0]]) * s, atol=1e-6)
            assert scene.labels["bin"].position[2] == pytest.approx(0.1 * s)
            assert tuple(scene.shapes["bin"].color) == tuple(task.frame("bin").color)
        finally:
            conn.close()


def test_the_rerun_recording_draws_the_glyph_data(path, tmp_path):
    session = Session(dataset=path, n_components=3)
    s = scale_of(session.task)
    folder = recording.record(session, tmp_path / "sessions", full_interval=math.inf)
    session.set_observed("bin", False)
    recording.stop_recording(folder)
    static = static_components(folder / "session.rrd")
    vertices = np.array(static[("/world/frames/bin/shape", "Mesh3D:vertex_positions")])
    np.testing.assert_allclose(vertices.min(0), np.array([-0.1, -0.05, 0.0]) * s, atol=1e-6)
    np.testing.assert_allclose(vertices.max(0), np.array([0.1, 0.05, 0.05]) * s, atol=1e-6)
    (strip,) = static[("/world/frames/bin/outline", "LineStrips3D:strips")]
    corners = np.array([[-0.1, -0.05], [0.1, -0.05], [0.1, 0.05], [-0.1, 0.05], [-0.1, -0.05]]) * s
    np.testing.assert_allclose(np.array(strip)[:, :2], corners, atol=1e-6)
    origin = np.array(static[("/world/frames/bin/axis", "Arrows3D:origins")])
    vector = np.array(static[("/world/frames/bin/axis", "Arrows3D:vectors")])
    np.testing.assert_allclose(origin[0, :2], [-0.15 * s, 0.0], atol=1e-6)
    np.testing.assert_allclose(vector[0], [0.3 * s, 0.0, 0.0], atol=1e-6)
    block = np.array(static[("/world/frames/block/shape", "Mesh3D:vertex_positions")])
    assert np.hypot(block[:, 0], block[:, 1]).max() == pytest.approx(0.03 * s, rel=1e-5)
