"""The many-tabs harness matches a drag's answer by value, whatever decimals the x field shows."""

from __future__ import annotations

import math
import threading
from types import SimpleNamespace

from workbench.server.load import X_STEP, DraggingTab


def _tab(x_span=(0.4, 0.8)):
    return SimpleNamespace(x_span=x_span)


def test_a_shown_x_names_its_drag_at_three_or_four_decimals() -> None:
    tab = _tab()
    for i in (0, 1, 7, 199, 200, 201, 399):
        x = DraggingTab.drag_x(tab, i)
        for decimals in (3, 4, 6):
            assert DraggingTab.nearest_x(tab, float(f"{x:.{decimals}f}")) == x


def test_the_zigzag_turns_back_and_a_shown_x_snaps_to_the_nearest_drag() -> None:
    tab = _tab()
    n = round(0.4 / X_STEP)
    assert DraggingTab.drag_x(tab, n) == 0.8 and DraggingTab.drag_x(tab, n + 1) == round(0.8 - X_STEP, 9)
    assert DraggingTab.drag_x(tab, 2 * n) == 0.4
    assert DraggingTab.nearest_x(tab, 0.4 + 0.6 * X_STEP) == round(0.4 + X_STEP, 9)
    assert DraggingTab.nearest_x(tab, 0.4 + 0.4 * X_STEP) == 0.4
    assert DraggingTab.nearest_x(tab, math.nan) is None


def test_an_answer_counts_as_drawn_once_and_answers_the_drags_it_overtook() -> None:
    """Drags 0-3 sent; a batch showing drag 1's x answers drags 0 and 1 (one drawn), a repeat of it
    draws nothing new, one showing drag 3 answers 2 and 3 (the second drawn)."""
    tab = SimpleNamespace(x_span=(0.4, 0.8), _cond=threading.Condition(), _answered_upto=-1,
                          _answer_time={}, _drawn=0)
    tab.nearest_x = lambda shown: DraggingTab.nearest_x(tab, shown)
    tab._index_of_x = {DraggingTab.drag_x(tab, i): i for i in range(4)}
    DraggingTab._on_x(tab, 1.0, DraggingTab.drag_x(tab, 1))
    DraggingTab._on_x(tab, 2.0, f"{DraggingTab.drag_x(tab, 1):.4f}")  # the same answer, as text
    DraggingTab._on_x(tab, 3.0, DraggingTab.drag_x(tab, 3))
    assert tab._drawn == 2
    assert tab._answer_time == {0: 1.0, 1: 1.0, 2: 3.0, 3: 3.0}
