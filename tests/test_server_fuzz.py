"""Malformed client input: the checks of :mod:`workbench.server.validate`, the guard's rate
limit, and a seeded fuzz of random GUI values and gizmo poses from a headless websocket client
against a real ``workbench serve`` (the server stays up, a new tab renders, the sessions hold
only finite values and replay, the console shows a few warning lines and no traceback)."""

from __future__ import annotations

import json
import math
import random
import signal
import time
from pathlib import Path
from types import SimpleNamespace

import msgspec.msgpack
import pytest
from test_server_cli import Served

from workbench import recording
from workbench.server import geometry, validate
from workbench.server.guard import OncePerWindow
from workbench.server.wsclient import ViserWebsocketClient

INPUT_TYPES = (
    "GuiNumberMessage", "GuiSliderMessage", "GuiMultiSliderMessage", "GuiDropdownMessage",
    "GuiCheckboxMessage", "GuiButtonMessage",
)
NAN, INF = float("nan"), float("inf")
BAD_VALUES = (
    "abc", "", "0.5", None, NAN, INF, -INF, [], [0.1, 0.2], [0.1, 0.2, 0.3], {"value": 1},
    True, 1e300, -1e300, [[0.1, 0.2]], ["a", "b"], [NAN, 1.0], [0.2, INF],
)


# -- the checks, case by case ----------------------------------------------------------------
def pose(position, wxyz, name="/frames/dust_1") -> dict:
    return {"type": "TransformControlsUpdateMessage", "name": name, "owner": "0",
            "position": position, "wxyz": wxyz}


@pytest.mark.parametrize(
    ("message", "reason"),
    [
        (pose([0.5, 0.1, 0.0], [NAN, 0.0, 0.0, 1.0]), "wxyz: [0] not a finite number: nan"),
        (pose([0.5, "a", 0.0], [1.0, 0.0, 0.0, 0.0]), "position: [1] not a number: 'a'"),
        (pose([0.5, 0.1], [1.0, 0.0, 0.0, 0.0]), "position: 2 values instead of 3"),
        (pose(None, [1.0, 0.0, 0.0, 0.0]), "position: not a list: None"),
        (pose([0.5, 0.1, 0.0], [1.0, 0.0, 0.0, 0.0], name=5), "name: not text: 5"),
        (pose([True, 0.1, 0.0], [1.0, 0.0, 0.0, 0.0]), "position: [0] not a number: True"),
        ({"type": "Nope"}, "unknown message type 'Nope'"),
        ([1, 2], "not a message map: [1, 2]"),
        ({"type": "GuiUpdateMessage", "uuid": "u"}, "missing field 'updates'"),
        ({"type": "GuiUpdateMessage", "uuid": "u", "updates": {}, "x": 1}, "unknown field 'x'"),
        ({"type": "GuiUpdateMessage", "uuid": "u", "updates": 3}, "updates: not a map: 3"),
    ],
)
def test_message_problem_names_the_field_and_why(message, reason) -> None:
    assert validate.message_problem(message) == reason


def test_well_formed_messages_pass() -> None:
    assert validate.message_problem(pose([0.5, 0.1, 0.0], [1.0, 0.0, 0.0, 0.0])) is None
    assert validate.message_problem(pose([1, 0, 0], [1, 0, 0, 0])) is None  # JS sends ints
    update = {"type": "GuiUpdateMessage", "uuid": "u", "updates": {"value": "abc"}}
    assert validate.message_problem(update) is None  # the value is checked against its input


def test_rotation_must_be_a_unit_quaternion() -> None:
    assert validate.rotation_problem([0.0, 0.0, 0.0, 1.0]) is None
    assert validate.rotation_problem([0.6, 0.0, 0.0, 0.8]) is None
    assert "norm 0" in validate.rotation_problem([0.0, 0.0, 0.0, 0.0])
    assert "norm 1e+300" in validate.rotation_problem([1e300, 0.0, 0.0, 0.0])


def number_input(value, low=None, high=None):
    return SimpleNamespace(value=value, props=SimpleNamespace(min=low, max=high))


@pytest.mark.parametrize(
    ("state", "value", "reason"),
    [
        (number_input(0.5, 0.0, 1.0), "abc", "not a number: 'abc'"),
        (number_input(0.5, 0.0, 1.0), None, "not a number: None"),
        (number_input(0.5, 0.0, 1.0), NAN, "not a finite number: nan"),
        (number_input(0.5, 0.0, 1.0), True, "not a number: True"),
        (number_input(0.5, 0.0, 1.0), [0.5], "not a number: [0.5]"),
        (number_input((0.0, 10.0), 0.0, 10.0), [0.0], "1 values instead of 2"),
        (number_input((0.0, 10.0), 0.0, 10.0), [0.0, "x"], "[1] not a number: 'x'"),
        (number_input(True), "yes", "not true/false: 'yes'"),
        (number_input(True), 1, "not true/false: 1"),
        (SimpleNamespace(value="a", props=SimpleNamespace(options=("a", "b"))), "c",
         "not one of the options: 'c'"),
        (SimpleNamespace(value="a", props=SimpleNamespace(options=("a", "b"))), 3, "not text: 3"),
    ],
)
def test_gui_value_must_fit_its_input(state, value, reason) -> None:
    assert validate.gui_update_problem(state, {"value": value}) == reason


def test_gui_values_that_fit_pass() -> None:
    assert validate.gui_update_problem(number_input(0.5, 0.0, 1.0), {"value": 1}) is None
    # Out of range is the Session's to refuse (with the range in its message), not malformed.
    assert validate.gui_update_problem(number_input(0.5, 0.0, 1.0), {"value": 1e300}) is None
    slider = number_input((0.0, 10.0), 0.0, 10.0)
    assert validate.gui_update_problem(slider, {"value": [2.5, 10.0]}) is None
    dropdown = SimpleNamespace(value="a", props=SimpleNamespace(options=("a", "b")))
    assert validate.gui_update_problem(dropdown, {"value": "b"}) is None
    assert "not a value update" in validate.gui_update_problem(dropdown, {"label": "b"})


def test_once_per_window_counts_what_it_suppresses() -> None:
    now = [0.0]
    limit = OncePerWindow(10.0, clock=lambda: now[0])
    assert limit.admit("a") == 0  # the first report of a kind goes through
    assert limit.admit("a") is None  # then only counted...
    assert limit.admit("b") == 0  # (each kind on its own)
    now[0] = 5.0
    assert limit.admit("a") is None
    now[0] = 10.0
    assert limit.admit("a") == 2  # ...until the window is over: 2 were suppressed
    assert limit.admit("a") is None
    assert limit.drain() == {"a": 1}
    assert limit.drain() == {}


# -- the fuzz against a real server ---------------------------------------------------------
def good_value(rng: random.Random, message: dict):
    """A value the browser could send for this input (from its creation message)."""
    props = message.get("props", {})
    kind = message["type"]
    if kind == "GuiCheckboxMessage":
        return rng.random() < 0.5
    if kind == "GuiDropdownMessage":
        return rng.choice(props["options"])
    low, high = props.get("min"), props.get("max")
    if low is None or high is None:
        low, high = (message["value"] - 1.0, message["value"] + 1.0)
    if kind == "GuiMultiSliderMessage":
        a, b = sorted(rng.uniform(low, high) for _ in range(2))
        return [a, max(b, a + (high - low) / 4)] if a + (high - low) / 4 <= high else [low, high]
    return rng.uniform(low, high)


def bad_pose(rng: random.Random) -> tuple[list, list]:
    """A gizmo pose with at least one malformed part."""
    position = [rng.choice([0.5, 0.1, NAN, INF, "a", None, 1e300]) for _ in range(3)]
    wxyz = list(geometry.yaw_to_wxyz(rng.uniform(-3, 3)))
    match rng.randrange(5):
        case 0:
            position = rng.choice([None, "x", [0.5], [0.5, 0.1, 0.0, 0.0], {"x": 1}])
        case 1:
            wxyz = rng.choice([[0.0] * 4, [NAN, 0.0, 0.0, 1.0], [1e300, 0.0, 0.0, 0.0], [1.0]])
        case _:
            position = [0.5, 0.1, 0.0] if all(isinstance(p, float) and math.isfinite(p)
                                              and abs(p) < 10 for p in position) else position
            if position == [0.5, 0.1, 0.0]:
                wxyz = [INF, 0.0, 0.0, 0.0]
    return position, wxyz


def fuzz(client: ViserWebsocketClient, rng: random.Random, n_messages: int) -> int:
    """Send ``n_messages`` random client messages (mostly malformed); returns how many were
    malformed."""
    inputs = [m for m in client.messages() if m["type"] in INPUT_TYPES]
    gizmos = client.messages("TransformControlsMessage")
    malformed = 0
    for _ in range(n_messages):
        roll = rng.random()
        if roll < 0.5:
            target = rng.choice(inputs)
            if target["type"] == "GuiButtonMessage" or rng.random() < 0.8:
                value = rng.choice(BAD_VALUES)
                malformed += 1
            else:
                value = good_value(rng, target)
            client.send({"type": "GuiUpdateMessage", "uuid": target["uuid"],
                         "updates": {"value": value}})
        elif roll < 0.9:
            gizmo = rng.choice(gizmos)
            if rng.random() < 0.8:
                position, wxyz = bad_pose(rng)
                malformed += 1
            else:
                position = [rng.uniform(0.3, 0.9), rng.uniform(-0.3, 0.3), 0.0]
                wxyz = list(geometry.yaw_to_wxyz(rng.uniform(-3, 3)))
            client.send({"type": "TransformControlsUpdateMessage", "name": gizmo["name"],
                         "owner": gizmo["owner"], "position": position, "wxyz": wxyz})
        else:
            client.send_raw(rng.choice([
                b"\xc1not msgpack", msgspec.msgpack.encode([1, 2]),
                msgspec.msgpack.encode({"type": "NoSuchMessage"}),
                msgspec.msgpack.encode({"type": "TransformControlsUpdateMessage", "name": "/x"}),
            ]))
            malformed += 1
        time.sleep(0.002)
    return malformed


def finite_only(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(finite_only(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_only(v) for v in value)
    return True


def reject_constant(name: str) -> float:
    raise AssertionError(f"events.jsonl holds {name}")


def read_lines(folder: Path) -> list[dict]:
    text = (folder / "events.jsonl").read_text()
    return [json.loads(line, parse_constant=reject_constant) for line in text.splitlines() if line]


def wait_for_event(folder_glob, predicate, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for folder in folder_glob():
            if any(predicate(line) for line in read_lines(folder)):
                return
        time.sleep(0.05)
    raise AssertionError("the marker drag was never recorded")


def test_fuzzed_client_input_is_ignored_quietly(tmp_path: Path) -> None:
    rng = random.Random(20141)
    served = Served("--sessions-dir", "recorded", "-k", "4", cwd=tmp_path)
    sessions = tmp_path / "recorded"
    try:
        client = ViserWebsocketClient(served.port)
        assert client.wait_for(lambda: len(client.messages("TransformControlsMessage")) == 3, 30)
        assert client.wait_for(lambda: len(client.messages("GuiButtonMessage")) >= 4, 30)
        malformed = fuzz(client, rng, 300)
        # A last, valid drag marks the end: once recorded, every message before it was handled.
        gizmo = client.messages("TransformControlsMessage")[0]
        client.send_transform_update(gizmo["name"], (0.61, 0.07, 0.0), geometry.yaw_to_wxyz(0.3),
                                     owner=gizmo["owner"])
        wait_for_event(lambda: sessions.iterdir(), lambda line: line.get("name") == "move_frame"
                       and line["args"]["x"] == pytest.approx(0.61))
        assert not client.closed, "the fuzzed client was disconnected"
        assert client.messages("NotificationShowMessage"), "the client was not told"
        # A text frame is no viser message at all: viser closes that connection (one line).
        rogue = ViserWebsocketClient(served.port)
        assert rogue.wait_for(lambda: len(rogue.messages("TransformControlsMessage")) == 3, 30)
        rogue.send_raw("not a binary frame")
        assert rogue.wait_for(lambda: rogue.closed, 30)
        # The server is still up: a new tab gets the whole workbench.
        fresh = ViserWebsocketClient(served.port)
        assert fresh.wait_for(lambda: len(fresh.messages("TransformControlsMessage")) == 3, 30)
        assert fresh.wait_for(lambda: len(fresh.messages("GuiUplotMessage")) >= 2, 30)
        for c in (client, fresh):
            c.close()
    finally:
        code, _out, err = served.stop(signal.SIGTERM)
    assert malformed > 150
    assert code == 0, err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert all(line.startswith("workbench: ") for line in lines), err
    assert len(lines) <= 8, err  # one per kind, plus the counts of the suppressed ones
    assert any("ignored a malformed GuiUpdateMessage" in line for line in lines), err
    assert any("ignored a malformed TransformControlsUpdateMessage" in line for line in lines)

    folders = sorted(sessions.iterdir())
    assert len(folders) == 3  # the fuzzed tab, the rogue one and the fresh one
    for folder in folders:
        log = read_lines(folder)  # no NaN / Infinity constants
        assert all(finite_only(line) for line in log)
        assert log[-1]["kind"] == "footer"
    fuzzed = max(folders, key=lambda f: len(read_lines(f)))
    log = read_lines(fuzzed)
    moves = [line for line in log if line.get("name") == "move_frame"]
    assert len({line["args"]["name"] for line in moves}) >= 2  # valid fuzz values moved frames
    recording.replay(fuzzed)  # the whole session replays
    # replayed up to the last move (a later fuzzed Reset may have moved the frames back since)
    last = moves[-1]
    replayed = recording.replay(fuzzed, until=last["seq"])
    args = last["args"]
    assert replayed.poses[args["name"]] == pytest.approx((args["x"], args["y"], args["yaw"]))
