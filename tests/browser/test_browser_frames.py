"""Hiding a frame and typing a frame's pose in the browser change what the page shows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from browser_driver import IMPORTANCE_TITLE, WorkbenchPage, wait_until

pytestmark = pytest.mark.browser

_PROPS_JS = """(name) => {
  const node = window.__viserSceneTree.getState()[name];
  return node ? {opacity: node.message.props.opacity,
                 color: Array.from(node.message.props.color)} : null;
}"""
_VISIBLE_JS = "(name) => window.__viserMutable.nodeRefFromName[name].visible"


def _series(plot: dict, name: str) -> np.ndarray:
    return plot["data"][plot["labels"].index(name)]


def test_unticking_observed_zeroes_the_importance_and_changes_the_trajectory(
    tab: WorkbenchPage,
) -> None:
    before = tab.importance()
    trajectory = tab.trajectory()
    assert before["dust_2"].max() > 0.5  # dust 2 matters somewhere in the movement
    box = tab.checkbox("dust_2", "observed")

    box.uncheck()
    plot = tab.wait_plot(
        IMPORTANCE_TITLE, lambda p: _series(p, "dust_2").max() == 0.0,
        "the importance of dust_2 to drop to 0",
    )
    # The other frames share all the importance, at every time step.
    others = np.stack([_series(plot, n) for n in ("robot", "dust_pan", "dust_1")])
    np.testing.assert_allclose(others.sum(axis=0), 1.0, atol=1e-6)
    hidden = wait_until(
        lambda: (t := tab.trajectory()) is not None and np.abs(t - trajectory).max() > 1e-3 and [t],
        "the trajectory to change",
    )[0]
    assert np.abs(hidden - trajectory).max() > 0.01
    assert not box.is_checked()
    assert tab.scene_label("/frames/dust_2/label") == "dust_2 (not observed)"
    # Drawn see-through in its own colour with a dashed outline, not made to vanish.
    shape = tab.page.evaluate(_PROPS_JS, "/frames/dust_2/shape")
    assert 0.25 <= shape["opacity"] <= 0.5 and shape["color"] == [0, 160, 0]
    assert tab.page.evaluate(_VISIBLE_JS, "/frames/dust_2/not_observed_outline")
    tab.wait_event("set_observed", lambda a: a == {"name": "dust_2", "flag": False})

    box.check()
    tab.wait_plot(
        IMPORTANCE_TITLE, lambda p: np.allclose(_series(p, "dust_2"), before["dust_2"], atol=1e-9),
        "the importance of dust_2 to come back",
    )
    wait_until(lambda: np.allclose(tab.trajectory(), trajectory, atol=1e-6),
               "the trajectory to come back")
    assert box.is_checked()
    assert tab.scene_label("/frames/dust_2/label") == "dust_2"
    assert tab.page.evaluate(_PROPS_JS, "/frames/dust_2/shape")["opacity"] is None
    assert not tab.page.evaluate(_VISIBLE_JS, "/frames/dust_2/not_observed_outline")
    tab.wait_event("set_observed", lambda a: a == {"name": "dust_2", "flag": True})


def test_typing_a_pose_moves_the_transform_control_and_the_trajectory(tab: WorkbenchPage) -> None:
    old_x, old_y, _ = tab.frame_pose("dust_1")
    trajectory = tab.trajectory()
    new = (0.3, 0.3, 45.0)  # x [m], y [m], yaw [deg]: a free spot on the table

    tab.set_number("dust_1", "x [m]", new[0])
    tab.set_number("dust_1", "y [m]", new[1])
    tab.set_number("dust_1", "yaw [deg]", new[2])
    wait_until(
        lambda: np.allclose(tab.frame_pose("dust_1"), (new[0], new[1], math.radians(new[2])),
                            atol=1e-6),
        "the dust_1 transform control to reach the typed pose",
    )
    tab.wait_event(
        "move_frame",
        lambda a: a["name"] == "dust_1" and np.allclose([a["x"], a["y"], a["yaw"]],
                                                        [new[0], new[1], math.radians(new[2])]),
    )

    def moved() -> np.ndarray | None:
        points = tab.trajectory()[:, :2]
        near_new = np.linalg.norm(points - new[:2], axis=1).min()
        return near_new < 0.03 and np.abs(points - trajectory[:, :2]).max() > 0.05 and [points]

    points = wait_until(moved, "the trajectory to pass by the moved dust_1")[0]
    # The broom now sweeps the new spot and no longer the old one.
    assert np.linalg.norm(points - (old_x, old_y), axis=1).min() > 0.05
    # The fields show what was typed.
    assert float(tab.number("dust_1", "x [m]")) == pytest.approx(new[0])
    assert float(tab.number("dust_1", "y [m]")) == pytest.approx(new[1])
    assert float(tab.number("dust_1", "yaw [deg]")) == pytest.approx(new[2])
