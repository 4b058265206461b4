"""The usable-workbench parts of the viser view, in-process with a real websocket client: the
resets and the user's threshold, Use K = N, the gate and novelty readouts, the comparison path."""

from __future__ import annotations

import numpy as np
import pytest
from test_server import running_app

from workbench.session import Session


@pytest.fixture(scope="module")
def app():
    with running_app() as application:
        yield application


def test_reset_frames_keeps_the_typed_threshold_and_reset_all_restores_it(conn) -> None:
    view, s = conn.view, conn.session
    default = Session().confidence_threshold
    assert view.confidence.threshold_field.enter("13")
    view.frames.observed_boxes["dust_2"].value = False
    view.playback.reset_button.value = True  # click "Reset frames"
    conn.settle(lambda: s.observed["dust_2"])
    assert s.confidence_threshold == 13.0 and view.confidence.threshold_field.text.value == "13"
    assert "Reset keeps it" in view.confidence.threshold_note.content
    assert "threshold is kept" in view.status.content
    view.playback.reset_all_button.value = True
    conn.settle(lambda: s.confidence_threshold == default)
    conn.settle(lambda: view.confidence.threshold_field.text.value == f"{default:g}")
    assert [e.args for e in s.events if e.name == "reset"] == [{"all": False}, {"all": True}]


def test_hidden_frame_draws_the_reference_path_and_the_gated_steps(conn) -> None:
    view, s = conn.view, conn.session
    assert not view.scene.reference.visible and not view.scene.gated.visible
    view.frames.observed_boxes["dust_1"].value = False
    conn.settle(lambda: view.scene.reference.visible)
    fresh = Session()  # every frame seen at the default poses
    np.testing.assert_allclose(view.scene.reference.points[:, 0, :2], fresh.reproduction.mean[:-1, :2],
                               atol=1e-5)
    view.confidence.threshold_field.enter("12")
    conn.settle(lambda: view.scene.gated.visible)
    gate = s.confidence_gate
    assert len(view.scene.gated.points) == int((gate[:-1] | gate[1:]).sum())
    assert "s, dust_1 not seen" in view.confidence.gate_info.content
    view.overlays.show_reference.value = False
    conn.settle(lambda: not view.scene.reference.visible)


def test_novel_placement_is_named_and_may_close_the_gate(conn) -> None:
    view, s = conn.view, conn.session
    assert not view.confidence.novelty_info.visible
    assert view.frames.pose_fields["dust_2"][0].enter("0.98")
    assert view.frames.pose_fields["dust_2"][1].enter("-0.55")
    conn.settle(lambda: view.confidence.novelty_info.visible)
    assert "dust_2 is farther from robot than in any demonstration" in view.confidence.novelty_info.content
    assert not s.confidence_gate.any()
    view.confidence.novelty_gate_box.value = True
    conn.settle(lambda: s.confidence_gate.all())
    assert s.events[-1].name == "set_novelty_gate"
    dust_2_x, dust_2_y, _ = view.frames.pose_fields["dust_2"]
    assert dust_2_x.enter("0.78") and dust_2_y.enter("-0.05")  # back home
    conn.settle(lambda: not view.confidence.novelty_info.visible)
    assert view.frames.pose_fields["dust_pan"][2].enter("90")  # the pan turned round (default -90 deg)
    conn.settle(lambda: view.confidence.novelty_info.visible)
    assert "dust_pan is turned" in view.confidence.novelty_info.content
    assert "The gate is closed where these frames are seen." in view.confidence.novelty_info.content


def test_use_k_refits_with_the_best_k_of_the_bic_scan(conn) -> None:
    view, s = conn.view, conn.session
    assert not view.model.use_k_button.visible
    assert view.model.k_from.enter("2") and view.model.k_to.enter("4")
    assert view.model.k_range.value == (2, 4)
    view.model.bic_button.value = True
    conn.settle(lambda: view.model.use_k_button.visible, timeout=60)
    best = s.model_selection.best_k
    assert view.model.use_k_button.label == f"Use K = {best}"
    view.model.use_k_button.value = True
    conn.settle(lambda: s.model.n_components == best, timeout=60)
    assert not view.model.stale_info.visible
    assert view.model.k_to.enter("1") is False  # from K = 2 > to K = 1: refused at the field
    assert view.model.k_to.error and "from K <= to K" in view.model.k_to.error


def test_gizmo_handles_are_not_drawn_on_the_frames_own_axes(conn) -> None:
    """The gizmo's arrows run from the frame's origin along its +x and +y; the frame's own axis
    line is drawn only behind the origin, so no arrow lies on it. The arrows stop at the edge."""
    view, s = conn.view, conn.session
    for name in s.movable_frames:
        points = np.asarray(view.scene.axes[name].points)
        assert points.shape == (1, 2, 3)
        assert (points[..., 0] <= 0).all() and (points[..., 1] == 0).all()
        assert points[..., 0].min() < 0  # still shows the principal axis
    # dust_1 at (0.55, 0.25) turned 0.4 rad: along +x the table's x = 1 edge comes first
    (x_low, x_high), (y_low, y_high), _ = view.scene.gizmos["dust_1"].translation_limits
    x, y, yaw = s.poses["dust_1"]
    assert x_high == pytest.approx((1.0 - x) / np.cos(yaw))
    assert x_low == pytest.approx(-(x - 0.15) / np.cos(yaw))
    assert y_high == pytest.approx((0.6 - y) / np.cos(yaw))  # the y axis (-sin, cos) leaves at y = 0.6


def _march(x: float, y: float, dx: float, dy: float, step: float) -> float:
    """Offset along (dx, dy) (step's sign) to the dust table's edge, by a slow march."""
    s = 0.0
    while 0.15 <= x + (s + step) * dx <= 1.0 and -0.6 <= y + (s + step) * dy <= 0.6:
        s += step
    return s


def test_a_drag_adds_to_the_gizmo_travel_and_the_next_limits_end_at_the_edge(conn) -> None:
    view, s = conn.view, conn.session
    x, y, yaw = s.poses["dust_2"]
    c, si = np.cos(yaw), np.sin(yaw)
    moved = (x + 0.1 * c, y + 0.1 * si, 0.002)  # 0.1 m along its own x axis
    conn.drag("dust_2", (x, y, 0.002), yaw, phase="start")
    conn.drag("dust_2", moved, yaw, phase="end")
    nx, ny = moved[:2]
    expected = (
        (0.1 + _march(nx, ny, c, si, -1e-4), 0.1 + _march(nx, ny, c, si, 1e-4)),  # travel 0.1
        (_march(nx, ny, -si, c, -1e-4), _march(nx, ny, -si, c, 1e-4)),
    )

    def limits_sent() -> bool:
        limits = view.scene.gizmos["dust_2"].translation_limits
        return np.allclose(limits[:2], expected, atol=2e-4)

    conn.settle(lambda: s.poses["dust_2"][0] == pytest.approx(moved[0]) and limits_sent())
