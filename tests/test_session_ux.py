"""Session parts of the usable workbench: reset and the user's threshold, play/pause, novelty of
a frame placement, typed-input limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.session import Session
from workbench.session.comparison import gated_intervals
from workbench.session.limits import input_limits, parse_input
from workbench.session.novelty import angle_ranges, heading_arc, pair_ranges
from workbench.tasks.task import wrap_angle


@pytest.fixture(scope="module")
def fresh_threshold() -> float:
    return Session().confidence_threshold


def test_reset_after_reading_a_hidden_frame_output_gives_the_fresh_threshold(fresh_threshold) -> None:
    s = Session()
    # dust_1: the converged default fit is confident enough without dust_2 (10.97 against the
    # threshold 10.9; the fit that stopped at iteration 37 on a drop gated it), not without dust_1
    s.set_observed("dust_1", False)
    assert s.confidence_gate.any()  # a view draws the hidden-frame outputs before Reset
    s.reset()
    assert s.confidence_threshold == fresh_threshold


def test_reset_keeps_a_threshold_the_user_set_and_reset_all_does_not(fresh_threshold) -> None:
    s = Session()
    s.set_confidence_threshold(13.0)
    s.move_frame("dust_1", x=0.7)
    s.set_time(2.0)
    s.reset()
    assert s.confidence_threshold == 13.0 and s.time == 0.0
    assert s.poses == Session().poses
    assert s.events[-1].args == {"all": False}
    s.reset(all=True)
    assert s.confidence_threshold == fresh_threshold
    assert s.events[-1].args == {"all": True}
    with pytest.raises(ValueError, match="all must be True or False"):
        s.reset(all="yes")


def test_reset_without_a_user_threshold_follows_the_refitted_model() -> None:
    s = Session()
    s.refit(n_components=3)
    s.reset()
    assert s.confidence_threshold == Session(n_components=3).confidence_threshold


def test_play_advance_pause_record_two_events() -> None:
    s = Session()
    s.set_time(1.0)
    seen = []
    s.subscribe(lambda event, _: seen.append((event.name, event.args)))
    s.play()
    s.advance(1.5)
    s.advance(2.25)
    assert s.time == 2.25 and s.playing
    s.pause()
    assert seen == [("play", {"t": 1.0}), ("pause", {"t": 2.25})]
    assert not s.playing and s.time == 2.25
    with pytest.raises(ValueError, match="not running"):
        s.pause()
    with pytest.raises(ValueError, match="only while playing"):
        s.advance(3.0)
    s.play(0.5)
    with pytest.raises(ValueError, match="already running"):
        s.play()
    with pytest.raises(ValueError, match="outside the movement"):
        s.advance(11.0)
    s.pause(4.0)
    assert s.time == 4.0


def test_pair_ranges_by_hand() -> None:
    demos = [{"a": (0.0, 0.0), "b": (1.0, 0.0)}, {"a": (0.0, 0.0), "b": (0.0, 2.0)}, {"a": (5.0, 5.0)}]
    # distances 1 and 2 (the third demonstration has no b): range [1, 2], margin 0.1 each side
    (far,) = pair_ranges(demos, {"a": (0.0, 0.0), "b": (3.0, 4.0)}, [("b", "a")])
    assert (far.distance, far.low, far.high, far.margin) == (5.0, 1.0, 2.0, pytest.approx(0.1))
    assert far.outside
    assert far.message("m") == (
        "b is farther from a than in any demonstration (5.00 m; demonstrations 1.00-2.00 m)"
    )
    (inside,) = pair_ranges(demos, {"a": (1.0, 1.0), "b": (1.0, 3.05)}, [("b", "a")])
    assert not inside.outside and inside.message() == ""  # 2.05 is within the margin
    (close,) = pair_ranges(demos, {"a": (0.0, 0.0), "b": (0.0, 0.85)}, [("b", "a")])
    assert close.outside and close.message().startswith("b is closer to a than in any")


def test_session_novelty_against_the_demonstrations_distances() -> None:
    s = Session()
    assert not s.novelty.novel and s.novelty.message == ""
    s.move_frame("dust_2", x=0.98, y=-0.55)
    # independent path: frame origins are the b columns 1 (x), 2 (y) of each demonstration
    robot, dust_2 = 0, 3
    seen = [math.hypot(*(d.b[0, dust_2, 1:3] - d.b[0, robot, 1:3])) for d in s.demoset.demos]
    pair = next(p for p in s.novelty.pairs if (p.frame, p.other) == ("dust_2", "robot"))
    assert pair.low == pytest.approx(min(seen)) and pair.high == pytest.approx(max(seen))
    assert pair.distance == pytest.approx(math.hypot(0.98, -0.55))
    assert pair.outside and "dust_2 is farther from robot than in any demonstration" in s.novelty.message
    assert not s.confidence_gate.any()  # reported only ...
    s.set_novelty_gate(True)
    assert s.confidence_gate.all()  # ... until the user lets it close the gate
    s.set_observation_window("dust_2", 2.0, 6.0)  # the gate closes only where dust_2 is seen
    np.testing.assert_array_equal(s.confidence_gate[s.log10_precision >= s.confidence_threshold],
                                  ((s.t >= 2.0) & (s.t <= 6.0))[s.log10_precision >= s.confidence_threshold])
    s.set_observed("dust_2", False)  # a hidden frame's placement does not matter
    assert not s.novelty.novel


def test_typed_inputs_are_refused_with_the_allowed_range_never_clamped() -> None:
    limits = input_limits(Session())
    assert parse_input(limits["n_components"], " 7 ") == 7
    assert parse_input(limits["reg"], "1e-8") == 1e-8
    assert parse_input(limits["yaw"], "1e9") == 1e9  # the field must not drop the "e"
    assert parse_input(limits["dust_1.x"], "0.45") == 0.45
    for key, text, reason in [
        ("n_components", "-3", r"n_components \(K\) must be 1 to 20, whole number; -3 is out of range"),
        ("n_components", "0", "out of range"),
        ("n_components", "500", "out of range"),
        ("n_components", "abc", r"n_components \(K\) must be a number, got 'abc' \(1 to 20, whole number\)"),
        ("n_components", "2.5", "whole number"),
        ("reg", "-1", r"reg must be > 0 and <= 1; -1 is out of range"),
        ("reg", "0", "out of range"),
        ("threshold", "nan", "finite"),
        ("threshold", "", "empty"),
        ("dust_1.x", "0", r"dust_1 x must be 0.15 to 1 m; 0 is out of range"),
        ("dust_1.t1", "11", r"0 to 10 s"),
    ]:
        with pytest.raises(ValueError, match=reason):
            parse_input(limits[key], text)
    # The Session refuses them too, with the field's message (one validator, one message).
    same = r"^n_components \(K\) must be 1 to 20, whole number; 500 is out of range$"
    with pytest.raises(ValueError, match=same):
        Session().refit(n_components=500)


def test_gated_intervals_by_hand() -> None:
    t = np.arange(8) * 0.5  # 0, 0.5, ..., 3.5
    gate = np.array([0, 1, 1, 0, 0, 1, 1, 1], dtype=bool)
    available = np.ones((8, 3), dtype=bool)
    available[1:3, 1] = False  # "a" unseen through the first run
    available[5, 2] = False  # "b" unseen for only part of the second run: seen there
    first, second = gated_intervals(t, gate, available, ("fixed", "a", "b"), ("a", "b"))
    assert (first.t0, first.t1, first.steps, first.unseen) == (0.5, 1.0, 2, ("a",))
    assert first.text == "0.5-1.0 s, a not seen"
    assert (second.t0, second.t1, second.steps, second.unseen) == (2.5, 3.5, 3, ())
    assert second.text == "2.5-3.5 s, every frame seen"
    assert gated_intervals(t, np.zeros(8, bool), available, ("fixed", "a", "b"), ("a", "b")) == ()


def test_reference_reproduction_is_every_frame_seen() -> None:
    s = Session()
    assert s.reference_reproduction is s.reproduction
    s.set_observed("dust_1", False)
    fresh = Session()  # every frame seen at the same poses: an independent session
    np.testing.assert_allclose(s.reference_reproduction.mean, fresh.reproduction.mean)
    assert np.abs(s.reproduction.mean - fresh.reproduction.mean).max() > 1e-3
    s.set_confidence_threshold(float(np.median(s.log10_precision)))
    intervals = s.gated_intervals()
    assert intervals and all(i.unseen == ("dust_1",) for i in intervals)
    assert sum(i.steps for i in intervals) == int(s.confidence_gate.sum())


def test_heading_arcs_by_hand() -> None:
    deg = math.radians
    low, width = heading_arc([deg(170), deg(-170)], 2 * math.pi)  # across the +-180 seam
    assert (low, width) == (pytest.approx(deg(170)), pytest.approx(deg(20)))
    low, width = heading_arc([deg(80), deg(-80)], math.pi)  # an ellipse: -80 is 100 modulo 180
    assert (low, width) == (pytest.approx(deg(80)), pytest.approx(deg(20)))
    assert heading_arc([1.0], 2 * math.pi) == (pytest.approx(1.0), 0.0)


def test_angle_ranges_by_hand() -> None:
    # b's heading against the line from a: 0 (b east of a, yaw 0), 0.5, and 0.2 (b north of a,
    # yaw pi/2 + 0.2); the fourth demonstration has no b. Arc [0, 0.5], margin 0.05.
    demos = [
        {"a": (0.0, 0.0, 0.0), "b": (1.0, 0.0, 0.0)},
        {"a": (0.0, 0.0, 0.0), "b": (1.0, 0.0, 0.5)},
        {"a": (0.0, 0.0, 1.0), "b": (0.0, 1.0, math.pi / 2 + 0.2)},
        {"a": (3.0, 3.0, 0.0)},
    ]
    periods = {"b": 2 * math.pi}

    def b_heading(a: tuple, b: tuple, periods: dict = periods):
        (result,) = angle_ranges(demos, {"a": a, "b": b}, [("b", "a")], periods)
        return result

    # b south of a and turned to face away from a's line: heading pi/2 - (-pi/2) = pi
    turned = b_heading((0.0, 0.0, 0.0), (0.0, -1.0, math.pi / 2))
    assert (turned.low, turned.width, turned.margin) == (0.0, 0.5, pytest.approx(0.05))
    assert turned.angle == pytest.approx(math.pi) and turned.excess == pytest.approx(math.pi - 0.5)
    assert turned.outside
    assert turned.message() == (
        "b is turned 151° from any demonstration (heading against the line from a: now -180°, "
        "demonstrations 0° to 29°)"
    )
    # the whole pair moved and turned together (a rigid motion) keeps b's heading: 0.3
    moved = b_heading((2.0, 2.0, 0.0), (2.0, 3.0, math.pi / 2 + 0.3))
    assert moved.angle == pytest.approx(0.3) and not moved.outside and moved.message() == ""
    # 0.54 is within the margin; 0.56 is not
    edge = b_heading((0.0, 0.0, 0.0), (1.0, 0.0, 0.54))
    assert not edge.outside
    past = b_heading((0.0, 0.0, 0.0), (1.0, 0.0, 0.56))
    assert past.outside and past.excess == pytest.approx(0.06)
    # an ellipse (period pi) turned half a turn is the same ellipse
    half = b_heading((0.0, 0.0, 0.0), (1.0, 0.0, 0.25 + math.pi), {"b": math.pi})
    assert half.angle == pytest.approx(0.25) and not half.outside


def test_session_flags_a_turned_frame_and_its_gate_closes() -> None:
    s = Session()
    x, y, yaw = s.poses["dust_pan"]
    s.move_frame("dust_pan", yaw=yaw + math.pi)  # same place, so no distance is novel
    assert not any(p.outside for p in s.novelty.pairs)
    # independent path: the pan's heading against the line from the robot in each demonstration
    # from its b column (x, y at 1, 2; yaw at 4), the excess as the distance to the nearest one
    pan = 1
    seen = [d.b[0, pan, 4] - math.atan2(d.b[0, pan, 2], d.b[0, pan, 1]) for d in s.demoset.demos]
    now = yaw + math.pi - math.atan2(y, x)
    nearest = min(abs(wrap_angle(now - v)) for v in seen)
    pan_robot = next(a for a in s.novelty.angles if (a.frame, a.other) == ("dust_pan", "robot"))
    assert pan_robot.outside and pan_robot.excess == pytest.approx(nearest)
    largest = max(a.excess for a in s.novelty.angles if a.frame == "dust_pan")
    assert f"dust_pan is turned {math.degrees(largest):.0f}° from any demonstration" in s.novelty.message
    assert s.novelty.message.count("dust_pan is turned") == 1  # one sentence per turned frame
    assert not s.confidence_gate.any()
    s.set_novelty_gate(True)
    s.set_observation_window("dust_pan", 2.0, 6.0)  # the gate closes where the pan is seen
    confident = s.log10_precision >= s.confidence_threshold
    np.testing.assert_array_equal(s.confidence_gate[confident], ((s.t >= 2.0) & (s.t <= 6.0))[confident])
    s.move_frame("dust_pan", yaw=yaw)
    assert not s.novelty.novel and not s.confidence_gate[confident].any()
