"""The allowed range of every typed input of the dust task, read from the refusals a user sees.

The expected messages are written out by hand from the dust task's definition: a workspace of
x 0.15-1 m and y -0.6-0.6 m, a time axis of 0-10 s, K and the BIC range between 1 and 20, reg in
(0, 1], and three movable frames (dust_pan, dust_1, dust_2).
"""

from __future__ import annotations

import math
import re

import pytest

from workbench.session import Session
from workbench.session.limits import Limit, input_limits, parse_input, parse_number

MOVABLE = ("dust_pan", "dust_1", "dust_2")


@pytest.fixture(scope="module")
def limits() -> dict[str, Limit]:
    return input_limits(Session())


def refusal(limit: Limit, text) -> str:
    with pytest.raises(ValueError) as error:
        parse_input(limit, text)
    return str(error.value)


def test_every_input_of_the_dust_task_has_a_limit(limits: dict[str, Limit]) -> None:
    per_frame = {f"{name}.{part}" for name in MOVABLE for part in ("x", "y", "t0", "t1")}
    assert set(limits) == {"n_components", "reg", "threshold", "time", "yaw", "bic_k"} | per_frame


@pytest.mark.parametrize(
    ("key", "inside", "outside", "message"),
    [
        ("n_components", ("1", "20"), "21",
         "n_components (K) must be 1 to 20, whole number; 21 is out of range"),
        ("bic_k", ("1", "20"), "0", "K of the BIC range must be 1 to 20, whole number; 0 is out of range"),
        ("reg", ("1e-12", "1"), "1.5", "reg must be > 0 and <= 1; 1.5 is out of range"),
        ("time", ("0", "10"), "10.5", "time must be 0 to 10 s; 10.5 is out of range"),
        ("time", ("0", "10"), "-0.5", "time must be 0 to 10 s; -0.5 is out of range"),
    ]
    + [
        (f"{name}.x", ("0.15", "1"), "1.25", f"{name} x must be 0.15 to 1 m; 1.25 is out of range")
        for name in MOVABLE
    ]
    + [
        (f"{name}.y", ("-0.6", "0.6"), "-0.7", f"{name} y must be -0.6 to 0.6 m; -0.7 is out of range")
        for name in MOVABLE
    ]
    + [
        (f"{name}.t0", ("0", "10"), "12", f"{name} observed from must be 0 to 10 s; 12 is out of range")
        for name in MOVABLE
    ]
    + [
        (f"{name}.t1", ("0", "10"), "-1", f"{name} observed until must be 0 to 10 s; -1 is out of range")
        for name in MOVABLE
    ],
)
def test_a_bound_itself_is_allowed_and_a_value_past_it_is_refused_with_the_range(
    limits: dict[str, Limit], key: str, inside: tuple[str, str], outside: str, message: str
) -> None:
    for text in inside:
        assert parse_input(limits[key], text) == float(text)
    assert refusal(limits[key], outside) == message


@pytest.mark.parametrize("key", ["n_components", "bic_k"])
def test_k_fields_take_whole_numbers_only(limits: dict[str, Limit], key: str) -> None:
    value = parse_input(limits[key], "4")
    assert value == 4 and isinstance(value, int)
    assert "must be a whole number (1 to 20, whole number), got 2.5" in refusal(limits[key], "2.5")


def test_reg_excludes_zero_but_allows_the_smallest_positive_value(limits: dict[str, Limit]) -> None:
    assert refusal(limits["reg"], "0") == "reg must be > 0 and <= 1; 0 is out of range"
    assert parse_input(limits["reg"], "5e-324") == 5e-324


@pytest.mark.parametrize(
    ("key", "what"),
    [("threshold", "the gate threshold (log10 precision)"), ("yaw", "yaw")],
)
def test_unbounded_inputs_take_any_finite_number_and_name_themselves(
    limits: dict[str, Limit], key: str, what: str
) -> None:
    assert parse_input(limits[key], "-1e300") == -1e300
    assert refusal(limits[key], "inf") == f"{what} must be a finite number, got 'inf' (any finite number)"
    assert refusal(limits[key], "") == f"{what} is empty; type a number (any finite number)"


def test_numbers_pass_as_numbers_and_booleans_are_refused(limits: dict[str, Limit]) -> None:
    assert parse_number(3, "K") == 3.0 and isinstance(parse_number(3, "K"), float)
    assert parse_number(-0.25, "x") == -0.25
    assert parse_input(limits["n_components"], 7) == 7
    with pytest.raises(ValueError, match=re.escape("K must be a number, got True")):
        parse_number(True, "K")
    with pytest.raises(ValueError, match=re.escape("x must be a finite number, got nan")):
        parse_number(math.nan, "x")
    with pytest.raises(ValueError, match=re.escape("x must be a finite number, got '-inf'")):
        parse_number("-inf", "x")


def test_a_limit_checks_a_value_that_did_not_come_through_parsing(limits: dict[str, Limit]) -> None:
    with pytest.raises(ValueError, match=re.escape("reg must be a finite number (> 0 and <= 1), got nan")):
        limits["reg"].check(math.nan)
    with pytest.raises(ValueError, match=re.escape("time must be a finite number (0 to 10 s), got inf")):
        limits["time"].check(math.inf)
    assert limits["time"].check(10.0) == 10.0 and limits["time"].check(0.0) == 0.0
