"""The novelty check's words and gate: distances against the demonstrations' range, computed here
from the demonstrations' recorded poses (``demoset.poses``) and hand-made positions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.session import Session
from workbench.session.novelty import PairRange, pair_ranges


def demonstrated(session: Session, frame: str, other: str) -> tuple[float, float]:
    """The smallest and largest distance of two frames over the demonstrations (their poses)."""
    seen = [math.dist(pose[frame][:2], pose[other][:2]) for pose in session.demoset.poses]
    return min(seen), max(seen)


@pytest.fixture
def far() -> Session:
    s = Session()
    s.move_frame("dust_2", x=0.98, y=-0.55)  # farther from the robot than any demonstration
    return s


def test_the_novelty_message_gives_the_distances_in_the_tasks_unit(far: Session) -> None:
    low, high = demonstrated(far, "dust_2", "robot")
    distance = math.hypot(0.98, -0.55)
    expected = (
        f"dust_2 is farther from robot than in any demonstration "
        f"({distance:.2f} m; demonstrations {low:.2f}-{high:.2f} m)"
    )
    assert expected in far.novelty.message
    assert far.novelty.unit == "m"


def test_a_pair_message_without_a_unit_has_bare_numbers() -> None:
    pair = PairRange("b", "a", distance=2.0, low=0.5, high=1.0, margin=0.05)
    assert pair.message() == "b is farther from a than in any demonstration (2.00; demonstrations 0.50-1.00)"
    closer = PairRange("b", "a", distance=0.1, low=0.5, high=1.0, margin=0.05)
    assert closer.message("cm") == (
        "b is closer to a than in any demonstration (0.10 cm; demonstrations 0.50-1.00 cm)"
    )
    assert PairRange("b", "a", distance=1.04, low=0.5, high=1.0, margin=0.05).message("m") == ""


def test_a_pair_no_demonstration_holds_is_skipped_and_the_rest_still_checked() -> None:
    demos = [{"a": (0.0, 0.0), "b": (1.0, 0.0)}, {"a": (0.0, 0.0), "c": (0.0, 2.0), "b": (3.0, 4.0)}]
    demos[0]["d"] = (5.0, 5.0)  # "d" only where "c" is not: no demonstration holds (d, c)
    now = {"a": (0.0, 0.0), "b": (0.0, 1.5), "c": (0.0, 1.0), "d": (1.0, 1.0)}
    ranges = pair_ranges(demos, now, [("d", "c"), ("b", "a")])
    assert ranges == (PairRange("b", "a", 1.5, 1.0, 5.0, 0.4),)


def test_the_novelty_gate_closes_every_step_where_an_outside_pairs_frames_are_both_seen(far: Session) -> None:
    outside = {(p.frame, p.other) for p in far.novelty.outside}
    assert ("dust_2", "robot") in outside and ("dust_2", "dust_1") in outside
    far.set_observation_window("dust_1", 0.0, 3.0)  # the pair with dust_1 only counts early
    expected = np.ones(len(far.t), dtype=bool)  # (dust_2, robot): both seen throughout
    np.testing.assert_array_equal(far.novelty_gate_steps(), expected)
    far.set_observation_window("dust_2", 6.0, 10.0)
    np.testing.assert_array_equal(far.novelty_gate_steps(), far.t >= 6.0)


def test_the_novelty_gate_flag_is_refused_by_name() -> None:
    with pytest.raises(ValueError) as error:
        Session().set_novelty_gate("yes")
    assert str(error.value) == "flag must be True or False, got 'yes'"


def test_the_novelty_gate_is_the_union_over_every_outside_pair() -> None:
    """Two dust areas almost on top of each other, near the pan: only pairs without the robot
    are outside, and with the pan seen early and dust_2 late the gate holds both stretches."""
    s = Session()
    s.move_frame("dust_1", x=0.7, y=-0.1)
    s.move_frame("dust_2", x=0.71, y=-0.1)
    pairs = {frozenset((p.frame, p.other)) for p in s.novelty.outside}
    assert pairs == {frozenset(("dust_1", "dust_pan")), frozenset(("dust_2", "dust_1"))}
    s.set_observation_window("dust_pan", 0.0, 3.0)
    s.set_observation_window("dust_2", 6.0, 10.0)
    np.testing.assert_array_equal(s.novelty_gate_steps(), (s.t <= 3.0) | (s.t >= 6.0))


def test_teaching_a_demonstration_at_the_new_placement_makes_it_familiar(far: Session) -> None:
    """The demonstrated distances are those of every demonstration, a taught one included: once
    dust_2 has been demonstrated 1.12 m from the robot, that distance is no longer novel (and a
    model selection made before the new demonstration no longer applies to it)."""
    assert ("dust_2", "robot") in {(p.frame, p.other) for p in far.novelty.outside}
    far.select_model_size([5, 6])
    samples = np.column_stack([np.arange(6.0), np.full(6, 0.5), np.zeros(6), np.full(6, 0.1), np.zeros(6)])
    far.add_demonstration(samples)  # taught with the frames where they are now
    assert ("dust_2", "robot") not in {(p.frame, p.other) for p in far.novelty.outside}
    assert far.model_selection is None
