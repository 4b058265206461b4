"""Setting viser handle properties only when their value changes.

viser skips an unchanged value too, but only after casting it against the property's type hints
(and, for a markdown's ``content``, after parsing the markdown). A drag's redraw sets some thirty
properties, most of them (visibility flags, readouts) to the value they already hold; comparing
first keeps that off the drag path.
"""

from __future__ import annotations

from typing import Any

_PLAIN = (bool, int, float, str, type(None))


def assign(handle: Any, **values: Any) -> None:
    """``handle.name = value`` for each item, skipped where the handle already holds ``value``
    (plain values and tuples of them; arrays are always assigned, viser compares them itself)."""
    for name, value in values.items():
        if not holds(handle, name, value):
            setattr(handle, name, value)


def holds(handle: Any, name: str, value: Any) -> bool:
    """Whether property ``name`` of ``handle`` already is the plain value (or tuple) ``value``."""
    return _is_plain(value) and _is_plain(current := getattr(handle, name)) and current == value


def _is_plain(value: Any) -> bool:
    if isinstance(value, tuple):
        return all(isinstance(item, _PLAIN) for item in value)
    return isinstance(value, _PLAIN)
