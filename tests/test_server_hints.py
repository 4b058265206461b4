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
