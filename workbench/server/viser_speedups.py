"""Drop-in faster versions of viser 1.1.1 internals on the drag path.

Every assignment to a handle's property (``handle.points = ...``, ``handle.visible = ...``) goes
through ``AssignablePropsBase._cast_value_recursive``, which compares the property's type hint
with ``npt.NDArray[np.float16]``, ``[np.float32]``, ``[np.float64]`` and ``[np.uint8]``, building
each alias anew (a ``typing`` substitution, a few microseconds) at every call and for every item
of a tuple. A drag sets about forty properties, so this was 7 % of a drag's redraw. The version
here compares with the same aliases built once; everything else is viser's code unchanged.
:func:`install` is called by the server; ``tests/test_viser_speedups.py`` checks that it casts
exactly as viser's own on every kind of value, and that viser is still the version it was
written against.

Private viser hook (9): ``AssignablePropsBase._cast_value_recursive`` is replaced; upstream,
building the ``npt.NDArray[...]`` aliases once at import in viser itself would remove it.

A scene node's ``position`` or ``wxyz`` is set through ``_scene_handles._set_pose_vector``,
which compares the new value with the current one by ``np.allclose``: some 50 us for three
floats, 60 % of the setter (the tool's pose is set at every drag). :func:`set_pose_vector` makes
the same comparison on the floats in Python. Private viser hook (11):
``viser._scene_handles._set_pose_vector`` is replaced; upstream, comparing the cast tuples
there would remove it.

A redraw is sent with :func:`send_batch`: viser's ``client.atomic()`` followed by
``client.flush()``, with one wake of viser's event loop instead of two. viser's ``atomic_end``
and ``flush`` each schedule a callback on the loop (a write to its wake-up socket): the first
wakes the connection's window loop, which finds the messages and waits for the window or a
flush; the second wakes it again to send. Between them the loop takes the interpreter lock
from the drawing thread twice. Measured with ``benchmarks/bench_tabs.py --repeat 2`` on the
2-core machine at a load of about 2 (two runs each, so a rough figure): the server's CPU per drawn
drag 8.2-9.4 -> 6.6-7.6 ms for a lone tab, 5.9-6.8 -> 5.0-5.8 ms among eight.

Private viser hook (10): the connection's ``AsyncMessageBuffer`` (``get_message_buffer()``,
its ``atomic_start``, ``buffer_lock``, ``atomic_counter``, ``message_event``, ``flush_event``
and ``event_loop``); upstream, a ``flush=True`` argument to ``atomic()`` would remove it.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt
import viser
from viser import _assignable_props_api as props_api
from viser import _scene_handles as scene_handles
from viser._scene_api import cast_vector

colors_to_uint8 = props_api.colors_to_uint8

VISER_VERSION = "1.1.1"
"""The viser whose ``_cast_value_recursive`` this replaces (see the module docstring)."""

_FLOAT16 = npt.NDArray[np.float16]
_FLOAT32 = npt.NDArray[np.float32]
_FLOAT64 = npt.NDArray[np.float64]
_UINT8 = npt.NDArray[np.uint8]
_ORIGINAL = props_api.AssignablePropsBase._cast_value_recursive
_ORIGINAL_SET_POSE = scene_handles._set_pose_vector
ALLCLOSE_RTOL, ALLCLOSE_ATOL = 1e-5, 1e-8
"""``np.allclose``'s default tolerances, which viser's pose setter uses."""


def cast_value_recursive(self: Any, hint: Any, value: Any, prop_name: str) -> Any:
    """viser's ``AssignablePropsBase._cast_value_recursive`` with its array aliases built once."""
    if hint == _FLOAT16:
        return np.asarray(value).astype(np.float16)
    elif hint == _FLOAT32:
        return np.asarray(value).astype(np.float32)
    elif hint == _FLOAT64:
        return np.asarray(value).astype(np.float64)
    elif hint == _UINT8 and "color" in prop_name:
        return colors_to_uint8(value)
    if isinstance(value, np.ndarray):
        return value
    if (
        isinstance(value, tuple)
        and hasattr(hint, "__origin__")
        and hint.__origin__ is tuple
        and hasattr(hint, "__args__")
        and len(hint.__args__) == 2
        and hint.__args__[1] is ...
    ):
        element_type = hint.__args__[0]
        return tuple(cast_value_recursive(self, element_type, item, prop_name) for item in value)
    return value


def install() -> bool:
    """Use :func:`cast_value_recursive` in viser if viser is :data:`VISER_VERSION`; another
    version keeps its own (returns False)."""
    if viser.__version__ != VISER_VERSION:
        return False
    props_api.AssignablePropsBase._cast_value_recursive = cast_value_recursive
    scene_handles._set_pose_vector = set_pose_vector
    return True


def set_pose_vector(current: np.ndarray, value: Any, length: int, queue: Any, make_message: Any) -> None:
    """viser's ``_set_pose_vector``: cast ``value`` to ``length`` floats; unless they are all close
    to ``current`` (as ``np.allclose(value, current)``), write them into ``current`` and queue
    ``make_message(value)``."""
    value_cast = cast_vector(value, length)
    if all_close(value_cast, current.tolist()):
        return
    current[:] = value_cast
    queue(make_message(value_cast))


def all_close(values: tuple[float, ...], current: list[float]) -> bool:
    """``np.allclose(values, current)`` for two float sequences of one length: each
    ``|a - b| <= atol + rtol |b|``, equal infinities close, a NaN never."""
    for a, b in zip(values, current, strict=True):
        if a == b:
            continue
        if math.isinf(a) or math.isinf(b) or not abs(a - b) <= ALLCLOSE_ATOL + ALLCLOSE_RTOL * abs(b):
            return False
    return True


def original_set_pose_vector(*args: Any) -> None:
    """viser's own ``_set_pose_vector`` (for the equivalence test)."""
    _ORIGINAL_SET_POSE(*args)


def original_cast_value_recursive(self: Any, hint: Any, value: Any, prop_name: str) -> Any:
    """viser's own version (for the equivalence test)."""
    return _ORIGINAL(self, hint, value, prop_name)


@contextlib.contextmanager
def send_batch(client: Any) -> Iterator[None]:
    """``with client.atomic(): ...`` then ``client.flush()``: the messages queued inside are
    applied by the client at once and sent right away, with one wake of viser's event loop
    (see the module docstring). Inside another atomic block of the same connection they wait
    for the outer block's end, as with ``atomic()``. Another viser version, or a handle without
    a connection of its own (a ``ViserServer`` standing in for a client), takes viser's own
    ``atomic()`` and ``flush()``."""
    connection = getattr(client, "_websock_connection", None)
    if viser.__version__ != VISER_VERSION or connection is None:
        with client.atomic():
            yield
        client.flush()
        return
    buffer = connection.get_message_buffer()
    buffer.atomic_start()
    try:
        yield
    finally:
        with buffer.buffer_lock:
            buffer.atomic_counter -= 1
            last = buffer.atomic_counter == 0
        if last:
            with contextlib.suppress(RuntimeError):  # the loop is closed: nothing to wake
                buffer.event_loop.call_soon_threadsafe(_send_now, buffer)


def _send_now(buffer: Any) -> None:
    """On viser's event loop: new messages are there, and their window is to be sent now."""
    buffer.message_event.set()
    buffer.flush_event.set()
