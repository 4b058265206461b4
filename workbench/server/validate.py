"""Checks of what a client sends, before viser decodes it: the wire shape of a message (its
fields against viser's type hints) and a GUI value against the input it targets.

Every check returns ``None`` when the input is fine, else a short reason that a user can read
("not a number: 'abc'"). No check raises on any input.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import reprlib
import types
import typing
from typing import Any

# Private viser hooks (5, 6): the message class of a type name and its cached type hints, to check
# a client message's shape before viser decodes it; upstream, a public message registry (e.g.
# ``viser.messages.message_class(name)``) would remove them.
import viser._messages as viser_messages
from viser.infra._messages import get_type_hints_cached

_short = reprlib.Repr()
_short.maxstring = 24
_short.maxother = 24
_short.maxlist = 4
_short.maxdict = 3

def short(value: object) -> str:
    """A repr of ``value`` short enough for one log line."""
    return _short.repr(value)


def message_type_of(mapping: object) -> type | None:
    """The viser message class named by a decoded client message, or None."""
    if not isinstance(mapping, dict):
        return None
    name = mapping.get("type")
    if not isinstance(name, str):
        return None
    return viser_messages.Message._subclass_from_type_string().get(name)


def message_problem(mapping: object) -> str | None:
    """What is wrong with the shape of a decoded client message, or None.

    Parameters
    ----------
    mapping : the msgpack-decoded frame (viser sends a map with a ``type`` key and the fields
        of that message type)

    Checks what viser's decoder would choke on or silently mangle: an unknown type, unknown or
    missing fields, and each field against its type hint (numbers finite, strings, booleans,
    tuples of the declared length, literals).
    """
    if not isinstance(mapping, dict):
        return f"not a message map: {short(mapping)}"
    message_type = message_type_of(mapping)
    if message_type is None:
        return f"unknown message type {short(mapping.get('type'))}"
    hints, required = _fields_of(message_type)
    unknown = sorted(str(k) for k in mapping if k != "type" and k not in hints)
    if unknown:
        return f"unknown field {short(unknown[0])}"
    for name in required:
        if name not in mapping:
            return f"missing field {name!r}"
    for name, hint in hints.items():
        if name in mapping:
            problem = value_problem(mapping[name], hint)
            if problem is not None:
                return f"{name}: {problem}"
    return None


@functools.cache
def _fields_of(message_type: type) -> tuple[dict[str, Any], tuple[str, ...]]:
    """``({wire field: type hint}, required field names)`` of a viser message type (cached:
    this runs for every message a client sends)."""
    hints = get_type_hints_cached(message_type)
    fields = dataclasses.fields(message_type)
    wire = {f.name: hints[f.name] for f in fields if f.name in hints}
    required = tuple(
        f.name for f in fields
        if f.init and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    )
    return wire, required


def value_problem(value: Any, annotation: Any) -> str | None:
    """Whether ``value`` (decoded msgpack) fits the type hint ``annotation``; None if it does.

    Hints this does not know (dicts, ``Any``, arrays, nested messages) accept anything, as
    viser's decoder does.
    """
    if annotation is float or annotation is int:
        return number_problem(value, integer=annotation is int)
    if annotation is str:
        return None if isinstance(value, str) else f"not text: {short(value)}"
    if annotation is bool:
        return None if isinstance(value, bool) else f"not true/false: {short(value)}"
    if annotation is bytes:
        return None if isinstance(value, bytes) else f"not bytes: {short(value)}"
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Literal:
        return None if value in args else f"not one of {short(list(args))}: {short(value)}"
    if origin is typing.Union or origin is types.UnionType:
        if value is None:
            return None if type(None) in args else "missing (null)"
        problems = [value_problem(value, arg) for arg in args if arg is not type(None)]
        return None if any(p is None for p in problems) else problems[0]
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return f"not a list: {short(value)}"
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif len(value) != len(args):
            return f"{len(value)} values instead of {len(args)}"
        for i, (item, arg) in enumerate(zip(value, args, strict=True)):
            problem = value_problem(item, arg)
            if problem is not None:
                return f"[{i}] {problem}"
        return None
    if origin is dict:
        return None if isinstance(value, dict) else f"not a map: {short(value)}"
    return None


def number_problem(value: Any, *, integer: bool = False) -> str | None:
    """None if ``value`` is a finite number (an int where ``integer``), else why not."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"not a number: {short(value)}"
    if not math.isfinite(value):
        return f"not a finite number: {value!r}"
    if integer and not isinstance(value, int):
        return f"not a whole number: {short(value)}"
    return None


def gui_update_problem(state: Any, updates: Any) -> str | None:
    """What is wrong with a client's ``GuiUpdateMessage.updates`` for the input ``state``.

    Parameters
    ----------
    state : viser's state of the GUI input (``handle._impl``: ``value``, ``props``)
    updates : the message's ``updates``; a browser sends exactly ``{"value": new_value}``

    The new value must have the kind of the current one (true/false, a finite number, text, a
    list of the same length) and, for a dropdown, be one of its options. A number outside the
    input's min/max passes: a browser's number field lets the user type one, and the Session's
    refusal says what the range is.
    """
    if not isinstance(updates, dict) or set(updates) != {"value"}:
        return f"not a value update: {short(updates)}"
    return _like_problem(state.value, updates["value"], getattr(state.props, "options", None))


def _like_problem(current: Any, value: Any, options: Any = None) -> str | None:
    """Whether ``value`` can replace ``current`` (see :func:`gui_update_problem`)."""
    if isinstance(current, bool):
        return None if isinstance(value, bool) else f"not true/false: {short(value)}"
    if isinstance(current, (int, float)):
        return number_problem(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            return f"not text: {short(value)}"
        if options is not None and value not in options:
            return f"not one of the options: {short(value)}"
        return None
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            return f"not a list: {short(value)}"
        if current and len(value) != len(current):
            return f"{len(value)} values instead of {len(current)}"
        for i, item in enumerate(value):
            problem = _like_problem(current[i] if current else item, item)
            if problem is not None:
                return f"[{i}] {problem}"
        return None
    return None


def rotation_problem(wxyz: Any) -> str | None:
    """None if ``wxyz`` (4 finite numbers, checked before) is a unit quaternion, up to the
    rounding of a browser's float32 maths (norm within 0.5..2), else why not."""
    norm = math.hypot(*(float(v) for v in wxyz))
    if not 0.5 <= norm <= 2.0:
        return f"wxyz is not a rotation (norm {norm:.3g}, a unit quaternion has norm 1)"
    return None
