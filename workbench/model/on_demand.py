"""Fitted attributes computed on first access, from the state the fit left.

A fit records what a diagnostic needs (a snapshot of the fitted model and its inputs) with
:func:`defer`; the attribute, declared on the class with :class:`on_demand`, computes it on first
access and keeps it, as an ordinary attribute from then on (``hasattr`` is True, assigning it
replaces it, as for any scikit-learn style fitted attribute). Until it is read it costs nothing:
a fit in a model selection sweep whose diagnostic nobody reads never computes it. Pickling a
model computes what is pending first (``resolved_state``), so that no training data travels with
it and a model fitted in another process has every attribute.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

_PENDING = "_pending_attributes"


class on_demand:  # noqa: N801 (used as a decorator, like functools.cached_property)
    """A fitted attribute ``name_`` computed by ``compute(*inputs)`` on first access, from the
    ``inputs`` that :func:`defer` recorded; an ``AttributeError`` when nothing was recorded (the
    model is not fitted, or was loaded without it)."""

    def __init__(self, compute: Callable[..., Any]) -> None:
        self._compute = compute
        self._name = compute.__name__
        self.__doc__ = compute.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self._name = name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        inputs = obj.__dict__.get(_PENDING, {}).get(self._name)
        if inputs is None:
            raise AttributeError(f"{type(obj).__name__!r} object has no attribute {self._name!r}")
        value = self._compute(*inputs)
        obj.__dict__[self._name] = value  # an instance attribute from now on (this is no data descriptor)
        obj.__dict__[_PENDING].pop(self._name, None)
        return value


def defer(obj: Any, name: str, *inputs: Any) -> None:
    """Forget ``obj.name`` and compute it from ``inputs`` on first access."""
    obj.__dict__.pop(name, None)
    obj.__dict__.setdefault(_PENDING, {})[name] = inputs


def snapshot(obj: Any) -> Any:
    """A shallow copy of ``obj`` without its pending attributes: what a deferred computation reads,
    unchanged when an attribute of ``obj`` is reassigned after the fit."""
    copy = object.__new__(type(obj))
    copy.__dict__.update({key: value for key, value in obj.__dict__.items() if key != _PENDING})
    return copy


def resolved_state(obj: Any) -> dict:
    """``obj.__dict__`` with every pending attribute computed (for ``__getstate__``)."""
    for name in list(obj.__dict__.get(_PENDING, {})):
        getattr(obj, name)
    return {key: value for key, value in obj.__dict__.items() if key != _PENDING}
