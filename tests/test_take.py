"""A take (the tool sampled while teaching) and its resampling into a demonstration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.server.take import Take, resample_take


def _line_take(n: int = 11) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A take at uneven times along x from 0 to 1 (x = elapsed fraction), heading 0.5 rad."""
    times = 100.0 + np.array([0.0, 0.1, 0.15, 0.4, 0.5, 0.55, 0.7, 0.8, 0.9, 0.95, 1.0])[:n] * 4
    u = (times - times[0]) / (times[-1] - times[0])
    positions = np.stack([u, 2.0 * u, np.full(n, 0.3)], axis=1)
    return times, positions, np.full(n, 0.5), np.ones((n, 2), dtype=bool)


def test_resampling_maps_the_take_onto_the_task_time_grid() -> None:
    times, positions, headings, observed = _line_take()
    task_times = np.linspace(0.0, 10.0, 5)
    base = np.full((5, 4), 7.0)  # x, y, z, angle; nothing left from the base here
    samples, available = resample_take(
        times, positions, headings, observed, task_times, base, (0, 1, 2), 3
    )
    # Hand computation: step k is at fraction k / 4 of the take, where x = k / 4, y = 2 x.
    expected = np.array([[10.0 * k / 4, k / 4, k / 2, 0.3, 0.5] for k in range(5)])
    np.testing.assert_allclose(samples, expected, atol=1e-12)
    assert available.shape == (5, 2) and available.all()


def test_outputs_the_take_does_not_set_come_from_the_base() -> None:
    times, positions, headings, observed = _line_take()
    base = np.column_stack([np.zeros(3), np.zeros(3), [4.0, 5.0, 6.0]])  # x, y, a third output
    samples, _ = resample_take(
        times, positions, headings, observed, np.array([0.01, 1.005, 2.0]), base, (0, 1), None
    )
    np.testing.assert_allclose(samples[:, 3], [4.0, 5.0, 6.0])
    np.testing.assert_allclose(samples[:, 1], [0.0, 0.5, 1.0], atol=1e-12)
    np.testing.assert_allclose(samples[:, 0], [0.01, 1.005, 2.0])


def test_heading_is_unwrapped_and_put_near_the_reference() -> None:
    # A turn through +180 degrees: 170, 180 (-180), -170 degrees is +20 degrees, not -340.
    times = np.array([0.0, 1.0, 2.0])
    headings = np.radians([170.0, -180.0, -170.0])
    positions = np.zeros((3, 3))
    samples, _ = resample_take(
        times, positions, headings, np.ones((3, 1), bool), np.array([0.0, 0.5, 1.0]),
        np.zeros((3, 4)), (0, 1, 2), 3, heading_reference=math.radians(170.0 - 360.0),
    )
    np.testing.assert_allclose(np.degrees(samples[:, 4]), [-190.0, -180.0, -170.0], atol=1e-9)


def test_a_frame_unticked_mid_take_is_missing_only_there() -> None:
    times = np.arange(11, dtype=float)  # one sample a second, 0..10 s
    observed = np.ones((11, 2), dtype=bool)
    observed[4:7, 1] = False  # frame 2 unticked from the 5th to the 7th sample
    task_times = np.linspace(0.0, 1.0, 21)  # steps at every half sample
    _, available = resample_take(
        times, np.zeros((11, 3)), np.zeros(11), observed, task_times, np.zeros((21, 2)), (0, 1), None
    )
    # Step k is at take time k / 2: held from the sample at floor(k / 2).
    expected = np.array([not 4 <= k // 2 < 7 for k in range(21)])
    np.testing.assert_array_equal(available[:, 1], expected)
    assert available[:, 0].all()


@pytest.mark.parametrize("times", [[5.0], [1.0, 1.0]])
def test_a_take_without_duration_is_refused(times: list[float]) -> None:
    n = len(times)
    with pytest.raises(ValueError, match="too short"):
        resample_take(np.array(times), np.zeros((n, 3)), np.zeros(n), np.ones((n, 1), bool),
                      np.linspace(0, 1, 5), np.zeros((5, 2)), (0, 1), None)


def test_take_records_samples_in_time_order() -> None:
    take = Take(["a", "b"])
    take.add(1.0, (0.1, 0.2, 0.0), 0.3, {"a": True, "b": False})
    take.add(1.0, (9.0, 9.0, 9.0), 9.0, {"a": True, "b": True})  # same time: dropped
    take.add(1.5, (0.4, 0.5, 0.0), 0.6, {"a": False, "b": True})
    times, positions, headings, observed = take.arrays()
    np.testing.assert_allclose(times, [1.0, 1.5])
    np.testing.assert_allclose(positions, [[0.1, 0.2, 0.0], [0.4, 0.5, 0.0]])
    np.testing.assert_allclose(headings, [0.3, 0.6])
    np.testing.assert_array_equal(observed, [[True, False], [False, True]])
    assert take.duration == pytest.approx(0.5) and len(take) == 2
    with pytest.raises(ValueError, match="finite"):
        take.add(2.0, (math.nan, 0.0, 0.0), 0.0, {"a": True, "b": True})


def _still_and_moving() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples every 0.5 s: still for 2 s, moving 1 s, still for 3 s, moving 1 s, still 1.5 s."""
    x = [0, 0, 0, 0, 0, 0.1, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.3, 0.4, 0.4, 0.4, 0.4]
    times = 0.5 * np.arange(len(x))
    positions = np.column_stack([x, np.zeros(len(x)), np.zeros(len(x))])
    return times, positions, np.zeros(len(x))


def test_a_take_drops_its_stillness_and_shortens_its_pauses() -> None:
    from workbench.server.take import trim_take

    times, positions, headings = _still_and_moving()
    keep, new_times, trimmed = trim_take(times, positions, headings, max_pause=1.0)
    # By hand: the movement starts at sample 4 (x leaves 0 after it) and ends at sample 14; the
    # pause is samples 6..12 (six intervals, 3 s) and is shortened to 1 s, each interval to 1/6 s.
    np.testing.assert_array_equal(keep, np.arange(4, 15))
    pause = 1.0 / 6.0
    expected = 2.0 + np.cumsum([0.0, 0.5, 0.5, *[pause] * 6, 0.5, 0.5])
    np.testing.assert_allclose(new_times, expected, atol=1e-12)
    assert (trimmed.lead, trimmed.tail, trimmed.pauses, trimmed.cut) == pytest.approx((2.0, 1.5, 1, 2.0))
    assert trimmed.describe() == ("trimmed 2.0 s of stillness before and 1.5 s after; shortened 1 "
                                  "pause by 2.0 s")
    keep, new_times, trimmed = trim_take(times, positions, headings, max_pause=5.0)
    np.testing.assert_allclose(np.diff(new_times), 0.5)  # a pause shorter than the limit stays
    assert trimmed.pauses == 0


def test_a_turn_on_the_spot_is_movement_and_a_take_that_never_moves_is_refused() -> None:
    from workbench.server.take import trim_take

    times = np.arange(5.0)
    positions = np.zeros((5, 3))
    keep, _, _ = trim_take(times, positions, np.array([0.0, 0.0, 0.5, 0.5, 0.5]))
    np.testing.assert_array_equal(keep, [1, 2])
    with pytest.raises(ValueError, match="the take never moved the tool"):
        trim_take(times, positions, np.zeros(5))
    with pytest.raises(ValueError, match="longest pause must be a positive"):
        trim_take(times, positions, np.zeros(5), max_pause=0.0)
