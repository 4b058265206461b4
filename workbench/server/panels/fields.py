"""Typed number fields that apply on Enter, never per keystroke, and refuse with a reason.

viser's number input sends every keystroke (and its client clamps and drops an ``e``), so a
half-typed value was applied. A :class:`TypedField` is a text input inside its own viser form:
the browser submits the form on Enter, and only then is the text parsed
(:func:`workbench.session.limits.parse_input`) and applied. A value that is not a number or out
of range is marked at the field (label and a line under it with the allowed range), nothing is
applied, one notification is shown, and the field keeps what the user typed until it is fixed.
viser 1.1.1 sends no blur event to the server, so leaving the field does not apply it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from workbench.session.limits import Limit, parse_input

__all__ = ["TypedField", "format_value"]

log = logging.getLogger(__name__)

INVALID_MARK = " ⚠"


def format_value(value: float, digits: int = 4) -> str:
    """A short text of ``value`` for a field (``0.55``, ``1e-04``, ``6``)."""
    if isinstance(value, int):
        return str(value)
    if value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e5):
        return f"{value:.3g}"
    return f"{round(value, digits):g}"


class TypedField:
    """A labelled text field bound to one Session input.

    Parameters
    ----------
    gui : the client's ``gui`` (the field is added in the current container)
    label : the field's label, e.g. ``"x [m]"``
    value : the initial value
    limit : what the field accepts (:class:`~workbench.session.limits.Limit`)
    apply : ``apply(value)`` on a valid Enter; a ``ValueError`` it raises marks the field too
    refuse : ``refuse(message, source=field)``: the view's one notification per refusal; when it
        is a view's ``refuse``, a later valid value in this field withdraws the refusal from the
        status line (the view's ``withdraw_refusal(field)``)
    hint : the tooltip (plain words); the allowed range is appended
    digits : decimals shown when the Session's value is written into the field
    """

    def __init__(
        self, gui: Any, label: str, value: float, limit: Limit,
        apply: Callable[[float], None], refuse: Callable[[str], None], *,
        hint: str = "", digits: int = 4, on_edit: Callable[[], None] | None = None,
    ) -> None:
        self.label, self.limit, self.digits = label, limit, digits
        self._apply, self._refuse, self._on_edit_hook = apply, refuse, on_edit
        self._withdraw = getattr(getattr(refuse, "__self__", None), "withdraw_refusal", None)
        self.shown = format_value(value, digits)
        self.error: str | None = None
        self.hint = f"{hint} Allowed: {limit.allowed}. Press Enter to apply.".strip()
        with gui.add_form(None) as form:
            self.text = gui.add_text(label, self.shown, hint=self.hint)
            self.note = gui.add_markdown("", visible=False)
        self.form = form
        self.text.on_update(self._on_edit)
        form.on_submit(self._on_submit)

    # -- the Session's value -> the field ----------------------------------------------------------
    def show(self, value: float) -> None:
        """Show the Session's ``value``, unless the user is typing or fixing a refused value
        *and* the Session's value did not change (a new value always wins)."""
        text = format_value(value, self.digits)
        if text == self.shown:
            return
        self.shown = text
        self.text.value = text
        self._mark(None)

    # -- user input -------------------------------------------------------------------------------
    @property
    def value(self) -> float | int | None:
        """The typed value, or None while the text is not a valid value."""
        try:
            return parse_input(self.limit, self.text.value)
        except ValueError:
            return None

    def enter(self, text: str) -> bool:
        """Type ``text`` and press Enter (what a browser sends); True when applied."""
        self.text.value = text
        return self.submit()

    def _on_edit(self, _event: Any) -> None:
        """A keystroke: never applied; a mark goes away once the text is valid."""
        if self.error is not None and self.value is not None:
            self._mark(None)
        if self._on_edit_hook is not None:
            try:
                self._on_edit_hook()
            except Exception:  # a readout must never break typing
                log.exception("field edit hook failed")

    def _on_submit(self, _event: Any) -> None:
        self.submit()

    def check(self) -> float | int | None:
        """The typed value; if it is invalid, mark the field, notify once and return None."""
        try:
            value = parse_input(self.limit, self.text.value)
        except ValueError as error:
            self._refused(str(error))
            return None
        self._mark(None)
        return value

    def submit(self) -> bool:
        """Parse and apply the typed text (Enter); True when applied."""
        value = self.check()
        if value is None:
            return False
        try:
            self._apply(value)
        except ValueError as error:  # the Session refused it (e.g. t0 after t1)
            self._refused(str(error))
            return False
        except Exception as error:  # a bug must not take the client down; show it
            log.exception("applying %s failed", self.label)
            self._refused(f"internal error: {error!r}")
            return False
        return True

    def _refused(self, message: str) -> None:
        self._mark(message)
        if self._withdraw is not None:
            self._refuse(message, source=self)
        else:
            self._refuse(message)

    def _mark(self, error: str | None) -> None:
        if error == self.error:
            return
        if error is None and self._withdraw is not None:
            self._withdraw(self)  # a valid value replaces this field's refusal
        self.error = error
        self.text.label = self.label if error is None else self.label + INVALID_MARK
        self.note.content = "" if error is None else f"⚠ {error}"
        self.note.visible = error is not None
