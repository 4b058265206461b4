"""A first-use hint (#29): a new tab says what to do first, above the frames it is about."""

from __future__ import annotations

from test_server import Connection, running_app

from workbench.server.panels.frames import FIRST_USE_HINT


def test_a_new_tab_says_to_drag_a_gizmo_and_untick_a_frame():
    with running_app() as app:
        conn = Connection(app)

        def hint() -> list[dict]:
            return [m for m in conn.client.messages("GuiMarkdownMessage")
                    if m["props"]["_markdown"] == FIRST_USE_HINT]

        assert conn.client.wait_for(hint)
        frames_folder = [m for m in conn.client.messages("GuiFolderMessage")
                         if m["props"]["label"] == "Frames"]
        assert hint()[0]["container_uuid"] == frames_folder[0]["uuid"]
        assert "Drag a frame's gizmo" in FIRST_USE_HINT and "untick **observed**" in FIRST_USE_HINT
        conn.close()


def test_pose_fields_show_positions_and_angles_with_the_same_decimals():
    from workbench.server.panels.fields import format_value
    from workbench.server.panels.frames import POSE_DIGITS

    with running_app() as app:
        conn = Connection(app)
        conn.session.move_frame("dust_1", x=0.4567891, y=0.2, yaw=0.4)  # yaw 22.918... deg
        conn.view.request_render()
        conn.settle(lambda: conn.view.frames.pose_fields["dust_1"][0].shown != "0.55")
        x_field, _, yaw_field = conn.view.frames.pose_fields["dust_1"]
        assert x_field.shown == format_value(0.4567891, POSE_DIGITS) == "0.457"
        assert yaw_field.shown == "22.918" and POSE_DIGITS == 3
        conn.close()
