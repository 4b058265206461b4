"""Argument validation of Session operations and the model settings a Session accepts."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from workbench.model.settings import COVARIANCES, E_STEPS, FUSIONS, MAX_COMPONENTS, MAX_REG
from workbench.model.settings import SETTINGS as SPECS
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

SETTINGS = ("n_components", "reg", "e_step", "random_state", "fusion", "covariance")
"""The model settings a Session takes; each is checked by its spec
(:data:`workbench.model.settings.SETTINGS`, with the workbench's bounds)."""
FIT_SETTINGS = tuple(name for name in SETTINGS if SPECS[name].fit)
"""Settings that change the fitted model (changing one refits)."""
REPRODUCE_SETTINGS = tuple(name for name in SETTINGS if not SPECS[name].fit)
"""Settings that only change the reproduction (changing one never refits)."""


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


def check_settings(settings: Mapping[str, Any]) -> dict:
    """Validated copy of model ``settings`` (a full or partial dict of :data:`SETTINGS`), each
    value checked by its spec with the workbench's bounds."""
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise ValueError(f"unknown model setting(s) {unknown}; known settings are {list(SETTINGS)}")
    return {key: SPECS[key].check(value, workbench=True) for key, value in settings.items()}
