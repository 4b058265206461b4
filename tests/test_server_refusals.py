"""A refusal in the status line is withdrawn by the next valid input of the same field, also
when that input changes no Session state (K and the BIC range only take effect on a button), and
stays while another field's input is valid (#29)."""

from __future__ import annotations

import pytest
from test_server import Connection, running_app

READY = "**Status:** Ready."


@pytest.fixture(scope="module")
def conn():
    with running_app() as app:
        connection = Connection(app)
        yield connection
        connection.close()


def test_a_valid_value_in_the_refused_field_withdraws_its_refusal(conn: Connection) -> None:
    view, s = conn.view, conn.session
    events = len(s.events)
    k_field = view.model.k_field
    assert not k_field.enter("0")  # K must be 1 to 20
    conn.settle(lambda: view.status.content.startswith("**Status:** refused"))
    assert "n_components (K) must be 1 to 20" in view.status.content
    assert view.model.k_to.enter("8")  # valid, but another field's: the refusal stays
    conn.settle()
    assert view.status.content.startswith("**Status:** refused") and k_field.error
    assert k_field.enter("5")  # valid: nothing is refitted (Refit does that), the refusal goes
    conn.settle(lambda: view.status.content == READY)
    assert not k_field.error and len(s.events) == events  # no Session event cleared it


def test_typing_a_valid_value_withdraws_the_refusal_before_enter(conn: Connection) -> None:
    view = conn.view
    field = view.model.k_from
    assert not field.enter("x")
    conn.settle(lambda: view.status.content.startswith("**Status:** refused"))
    field.text.value = "3"  # a keystroke makes the text valid: the field's mark and the refusal go
    conn.settle(lambda: view.status.content == READY)
    assert not field.error


def test_another_fields_later_refusal_is_not_withdrawn_by_the_first(conn: Connection) -> None:
    view = conn.view
    first, second = view.model.k_from, view.model.k_to
    assert not first.enter("0")
    assert not second.enter("99")
    conn.settle(lambda: "99" in view.status.content or "20" in view.status.content)
    shown = view.status.content
    assert first.enter("2")  # the first field is fixed; the second field's refusal is current
    conn.settle()
    assert view.status.content == shown and second.error
    assert second.enter("9")
    conn.settle(lambda: view.status.content == READY)
