"""Real mouse input on a task with 3D frames: ``workbench serve`` on a hand-built 3D set, the cup's
6-DoF gizmo dragged along its own z arrow with the mouse in headless Chromium."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from browser_driver import ACTION_TIMEOUT, VIEWPORT, WorkbenchPage, WorkbenchServer, wait_until

from workbench import io

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _spatial import demoset  # noqa: E402

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def spatial_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WorkbenchServer]:
    """``workbench serve spatial.npz -k 3`` (two frames turned in 3D)."""
    folder = tmp_path_factory.mktemp("spatial")
    path = io.save_dataset(folder / "spatial.npz", demoset(poses=True))
    server = WorkbenchServer(folder / "sessions", [str(path), "-k", "3"]).start()
    try:
        yield server
    finally:
        code = server.stop()
    assert code == 0, "".join(server.output)


def test_dragging_a_3d_gizmo_along_its_z_arrow_lifts_the_frame_and_moves_the_path(
    browser: Any, spatial_server: WorkbenchServer
) -> None:
    context = browser.new_context(viewport=VIEWPORT)
    context.set_default_timeout(ACTION_TIMEOUT * 1000)
    try:
        tab = WorkbenchPage(context.new_page(), spatial_server).open()
        tab.dismiss_notifications()
        state = tab.page.evaluate("() => window.__viserSceneTree.getState()['/frames/cup'].message.props")
        assert list(state["active_axes"]) == [True, True, True] and not state["disable_rotations"]
        before = tab.drawn_matrix("/frames/cup")
        trajectory = tab.trajectory()
        assert np.ptp(trajectory[:, 2]) > 0.1  # a 3D path, not flat on a surface

        tab.drag_gizmo_arrow("/frames/cup", 2, 70, steps=10)  # along the cup's own z axis

        event = tab.wait_event("move_frame", lambda a: a["name"] == "cup")
        def lifted() -> list[np.ndarray]:
            m = tab.drawn_matrix("/frames/cup")
            return [m] if np.linalg.norm(m[:3, 3] - before[:3, 3]) > 0.01 else []

        (moved,) = wait_until(lifted, "the cup to move with the mouse")
        # Along the arrow: the displacement is parallel to the cup's z axis, the rotation unchanged.
        shift = moved[:3, 3] - before[:3, 3]
        z_axis = before[:3, 2] / np.linalg.norm(before[:3, 2])
        assert np.linalg.norm(shift - np.dot(shift, z_axis) * z_axis) < 0.05 * np.linalg.norm(shift)
        np.testing.assert_allclose(moved[:3, :3], before[:3, :3], atol=1e-6)
        assert event["args"]["z"] != pytest.approx(before[2, 3], abs=1e-4)
        last = wait_until(lambda: [e for e in tab.events() if e["name"] == "move_frame"][-1:],
                          "the last move_frame")[-1]
        wait_until(lambda: abs(float(tab.number("cup", "z [m]")) - last["args"]["z"]) < 1e-3,
                   "the z field to show the dragged pose")
        wait_until(lambda: np.abs(tab.trajectory() - trajectory).max() > 0.005,
                   "the 3D trajectory to follow the lifted cup")
        assert not tab.page_errors
    finally:
        context.close()
