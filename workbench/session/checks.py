"""Argument validation of Session operations and the model settings a Session accepts."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from workbench.model.reproduction import COVARIANCES, FUSIONS
from workbench.model.tpgmm import E_STEPS
from workbench.tasks.task import wrap_angle

__all__ = [
    "COVARIANCES",
    "E_STEPS",
    "FIT_SETTINGS",
    "FUSIONS",
    "MAX_COMPONENTS",
    "MAX_REG",
    "REPRODUCE_SETTINGS",
    "SETTINGS",
    "check_settings",
    "flag",
    "integer",
    "number",
    "wrap_angle",
]

MAX_COMPONENTS = 20
"""Largest number of Gaussian components a Session accepts."""
MAX_REG = 1.0
"""Largest regularisation a Session accepts (``reg * I`` in squared output units)."""

FIT_SETTINGS = ("n_components", "reg", "e_step", "random_state")
"""Settings that change the fitted model (changing one refits)."""
REPRODUCE_SETTINGS = ("fusion", "covariance")
"""Settings that only change the reproduction (changing one never refits)."""
SETTINGS = FIT_SETTINGS + REPRODUCE_SETTINGS


def number(value: Any, what: str) -> float:
    """A finite float, or ``ValueError`` saying what is wrong."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{what} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return value


def flag(value: Any, what: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{what} must be True or False, got {value!r}")
    return bool(value)


def integer(value: Any, what: str) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, float | np.floating) and float(value).is_integer():
        value = int(value)
    if not isinstance(value, int | np.integer):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    return int(value)


def _choice(value: Any, choices: tuple[str, ...], what: str) -> str:
    if value not in choices:
        raise ValueError(f"{what} must be one of {choices}, got {value!r}")
    return str(value)


def check_settings(settings: Mapping[str, Any]) -> dict:
    """Validated copy of model ``settings`` (a full or partial dict of :data:`SETTINGS`)."""
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise ValueError(f"unknown model setting(s) {unknown}; known settings are {list(SETTINGS)}")
    out: dict[str, Any] = {}
    for key, value in settings.items():
        if key == "n_components":
            k = integer(value, "n_components (K)")
            if not 1 <= k <= MAX_COMPONENTS:
                raise ValueError(f"n_components (K) must be between 1 and {MAX_COMPONENTS}, got {k}")
            out[key] = k
        elif key == "reg":
            reg = number(value, "reg")
            if not 0.0 < reg <= MAX_REG:
                raise ValueError(f"reg must be in (0, {MAX_REG}], got {reg!r}; e.g. 1e-4")
            out[key] = reg
        elif key == "e_step":
            out[key] = _choice(value, E_STEPS, "e_step")
        elif key == "fusion":
            out[key] = _choice(value, FUSIONS, "fusion")
        elif key == "covariance":
            out[key] = _choice(value, COVARIANCES, "covariance")
        elif key == "random_state":
            out[key] = None if value is None else integer(value, "random_state")
    return out
