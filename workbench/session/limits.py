"""The allowed range of every number a user types (model settings, threshold, poses, windows).

One place says what each input accepts, so a GUI field can mark a typed value as invalid with
the allowed range *before* anything is applied, and the refusal reads the same as the Session's
own (:mod:`workbench.session.checks`): a value is refused with its reason, never clamped or
replaced. :func:`parse_input` turns typed text into a value or raises ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from workbench.session.checks import MAX_COMPONENTS, MAX_REG

__all__ = ["Limit", "input_limits", "parse_input", "parse_number"]


@dataclass(frozen=True)
class Limit:
    """What one input accepts.

    Attributes
    ----------
    what : str, the input's name in messages ("K", "reg", "dust_1 x")
    low, high : float or None, the bounds (None: unbounded)
    integer : bool, whole numbers only
    low_open : bool, ``low`` itself excluded (``reg > 0``)
    unit : str, appended to the range in messages ("m", "s", "deg")
    """

    what: str
    low: float | None = None
    high: float | None = None
    integer: bool = False
    low_open: bool = False
    unit: str = ""

    @property
    def allowed(self) -> str:
        """The allowed range in words, e.g. ``"1 to 20, whole number"``, ``"> 0 and <= 1"``."""
        unit = f" {self.unit}" if self.unit else ""
        if self.low is None and self.high is None:
            text = "any finite number"
        elif self.low_open:
            text = f"> {self.low:g} and <= {self.high:g}{unit}"
        elif self.high is None:
            text = f">= {self.low:g}{unit}"
        elif self.low is None:
            text = f"<= {self.high:g}{unit}"
        else:
            text = f"{self.low:g} to {self.high:g}{unit}"
        return f"{text}, whole number" if self.integer else text

    def check(self, value: float) -> float | int:
        """``value`` if allowed, else ``ValueError`` naming the allowed range."""
        if not math.isfinite(value):
            raise ValueError(f"{self.what} must be a finite number ({self.allowed}), got {value!r}")
        if self.integer:
            if not float(value).is_integer():
                raise ValueError(f"{self.what} must be a whole number ({self.allowed}), got {value:g}")
            value = int(value)
        too_low = self.low is not None and (value <= self.low if self.low_open else value < self.low)
        too_high = self.high is not None and value > self.high
        if too_low or too_high:
            raise ValueError(f"{self.what} must be {self.allowed}; {value:g} is out of range")
        return value


def parse_number(text: Any, what: str) -> float:
    """The number typed in ``text`` (``"0.45"``, ``"1e-4"``, ``" -3 "``), or ``ValueError``."""
    if isinstance(text, bool):
        raise ValueError(f"{what} must be a number, got {text!r}")
    if isinstance(text, int | float):
        value = float(text)
    else:
        stripped = str(text).strip()
        if not stripped:
            raise ValueError(f"{what} is empty; type a number")
        try:
            value = float(stripped)
        except ValueError:
            raise ValueError(f"{what} must be a number, got {stripped!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {text!r}")
    return value


def input_limits(session: Any) -> dict[str, Limit]:
    """Limits of the inputs of ``session``: ``n_components``, ``reg``, ``threshold``, ``time``,
    ``yaw`` (and ``roll``, ``pitch``), and per movable frame ``"<name>.x"``, ``"<name>.y"`` (and
    ``"<name>.z"`` for a 3D task), ``"<name>.t0"``, ``"<name>.t1"`` (the workspace and the time
    axis of its task)."""
    task = session.task
    (x0, x1), (y0, y1) = task.workspace
    start, end = task.time_range
    length = task.output_units[task.position_dims[0]]
    limits = {
        "n_components": Limit("K", 1, MAX_COMPONENTS, integer=True),
        "reg": Limit("reg", 0.0, MAX_REG, low_open=True),
        "threshold": Limit("the gate threshold (log10 precision)"),
        "time": Limit("time", start, end, unit="s"),
        "yaw": Limit("yaw", unit="deg"),
        "bic_k": Limit("K of the BIC range", 1, MAX_COMPONENTS, integer=True),
    }
    for name in task.movable_frames:
        limits[f"{name}.x"] = Limit(f"{name} x", x0, x1, unit=length)
        limits[f"{name}.y"] = Limit(f"{name} y", y0, y1, unit=length)
        if "z" in task.pose_coordinates:  # a 3D task: its height range, and roll and pitch
            z0, z1 = task.height_range
            limits[f"{name}.z"] = Limit(f"{name} z", z0, z1, unit=length)
            limits.update(roll=Limit("roll", unit="deg"), pitch=Limit("pitch", unit="deg"))
        limits[f"{name}.t0"] = Limit(f"{name} observed from", start, end, unit="s")
        limits[f"{name}.t1"] = Limit(f"{name} observed until", start, end, unit="s")
    return limits


def parse_input(limit: Limit, text: Any) -> float | int:
    """Typed ``text`` as the value ``limit`` allows, or ``ValueError`` with the allowed range."""
    try:
        value = parse_number(text, limit.what)
    except ValueError as error:
        raise ValueError(f"{error} ({limit.allowed})") from None
    return limit.check(value)
