"""workbench.server.props: a handle's property is set only when its value changes."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from workbench.server.props import assign, holds


class Recorded:
    """An object that records every attribute assignment."""

    def __init__(self, **values) -> None:
        object.__setattr__(self, "set", [])
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value) -> None:
        self.set.append(name)
        object.__setattr__(self, name, value)


def test_unchanged_plain_values_are_skipped_and_changed_ones_set() -> None:
    handle = Recorded(visible=True, content="a", value=(0.0, 1.0), points=np.zeros(3))
    assign(handle, visible=True, content="a", value=(0.0, 1.0))
    assert handle.set == []
    assign(handle, visible=False, content="b", value=(0.0, 2.0))
    assert handle.set == ["visible", "content", "value"]
    assert (handle.visible, handle.content, handle.value) == (False, "b", (0.0, 2.0))


def test_arrays_are_always_handed_to_viser() -> None:
    points = np.zeros(3)
    handle = Recorded(points=points)
    assign(handle, points=points)
    assert handle.set == ["points"]
    assert not holds(handle, "points", points)


def test_a_value_of_another_kind_than_the_current_one_is_set() -> None:
    handle = Recorded(content=None, visible=1)
    assign(handle, content="x", visible=True)  # 1 == True, but both plain: skipped
    assert handle.set == ["content"]


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def test_viser_handles_read_back_what_assign_compares(server) -> None:
    """The properties the view assigns this way read back from viser's handles as plain values."""
    lines = server.scene.add_line_segments("/t/lines", np.zeros((1, 2, 3)), colors=(0, 0, 0),
                                           visible=False)
    markdown = server.gui.add_markdown("hello", visible=True)
    checkbox = server.gui.add_checkbox("box", initial_value=False)
    assert holds(lines, "visible", False) and not holds(lines, "visible", True)
    assert holds(markdown, "content", "hello") and holds(markdown, "visible", True)
    assert holds(checkbox, "value", False)
    assign(lines, visible=True)
    assign(markdown, content="bye", visible=False)
    assert lines.visible and markdown.content == "bye" and not markdown.visible
