"""The Undo button (#29): a change made in the GUI is taken back, the GUI shows the state before
it, the button is disabled with nothing to undo and refuses during a take; and the page script
that presses it from the keyboard is one inert-looking image tag."""

from __future__ import annotations

import html
import re

from test_server import Connection, running_app

from workbench.server.page_script import ANCHOR, STOPPED_MESSAGE, page_script_html


def test_undo_takes_back_a_typed_move_and_a_hidden_frame() -> None:
    with running_app() as app:
        conn = Connection(app)
        view, s = conn.view, conn.session
        undo = view.playback.undo_button
        assert undo.disabled
        before = s.poses["dust_1"]
        x_field = view.frames.pose_fields["dust_1"][0]
        assert x_field.enter("0.61")
        view.frames.observed_boxes["dust_2"].value = False
        conn.settle(lambda: not s.observed["dust_2"] and not undo.disabled)
        undo.value = True  # click Undo: the frame is observed again
        conn.settle(lambda: s.observed["dust_2"] and view.frames.observed_boxes["dust_2"].value)
        assert view.status.content == "**Status:** Undone: the frame's observed flag."
        undo.value = True  # and the move goes
        conn.settle(lambda: s.poses["dust_1"] == before and undo.disabled)
        assert x_field.text.value == x_field.shown == "0.55"
        assert [e.args for e in s.events if e.name == "undo"] == [
            {"undoes": "set_observed"}, {"undoes": "move_frame"}]
        conn.close()


def test_undo_is_refused_during_a_take() -> None:
    with running_app() as app:
        conn = Connection(app)
        view, s = conn.view, conn.session
        view.frames.pose_fields["dust_2"][1].enter("0.1")
        conn.settle(lambda: not view.playback.undo_button.disabled)
        view.teach.record_button.value = True
        conn.settle(lambda: view.teach.recording)
        view.playback.undo_button.value = True
        conn.settle(lambda: "press Stop (or Discard) before Undo" in view.status.content)
        assert s.poses["dust_2"][1] == 0.1 and not any(e.name == "undo" for e in s.events)
        conn.close()


def test_the_page_script_is_one_image_whose_onerror_holds_the_labels() -> None:
    tag = page_script_html({"play": ("Play", "Pause"), "undo": ("Undo",)})
    match = re.fullmatch(rf'<img {ANCHOR} alt="" src="data:," style="display:none" onerror="([^"]*)">', tag)
    assert match, tag
    code = html.unescape(match.group(1))
    assert '{"play": ["Play", "Pause"], "undo": ["Undo"]}' in code
    assert f'"{STOPPED_MESSAGE.replace("`", "")}"' in code and "<" not in match.group(1)


def test_every_undoable_change_has_its_words_in_the_status_line() -> None:
    from workbench.server.panels.playback import UNDONE
    from workbench.session.undoing import UNDOABLE

    assert set(UNDONE) == set(UNDOABLE)
