"""``fill_gaps`` vectorised further against the implementation it replaced (``_fill_gaps_reference``,
frozen copies of ``memory.py``, ``memory_kalman.py`` and ``memory_noise.py``): the same numbers bit
for bit. The rewrite gathers and scatters with ``np.take`` / ``put`` on flat views, runs the
running maxima along the steps and reads contiguous positions; the filters over the windows keep
the stacked ``2 x 2`` matmuls (BLAS fuses multiply-adds, which entry-wise numpy cannot reproduce,
and a velocity extrapolated over a long gap amplifies the last bits past 1e-12).
"""

from __future__ import annotations

import numpy as np
import pytest
from _fill_gaps_reference.memory import fill_gaps as reference_fill_gaps

from workbench.model import Demonstration, TaskParameters, fill_gaps


def occluded(seed: int, n_steps: int, n_frames: int, rotating: bool = False):
    """Frames moving along slow curves (100 Hz), each but frame 0 hidden in random gaps of 5 to
    500 steps, one of them before its first sighting and after its last; ``rotating``: per-step
    rotations too."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, n_steps / 100.0, n_steps)
    b = np.zeros((n_steps, n_frames, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(n_frames, 2))
    b[..., 1:] = np.sin(0.3 * t[:, None, None] + phase) + 0.001 * rng.normal(size=(n_steps, n_frames, 2))
    available = np.ones((n_steps, n_frames), dtype=bool)
    for j in range(1, n_frames):
        n = int(rng.integers(0, 30))
        available[:n, j] = False
        while n < n_steps:
            n += int(rng.integers(10, 1000))
            length = int(rng.integers(5, 500))
            available[n : n + length, j] = False
            n += length
    available[-40:, n_frames - 1] = False
    if not rotating:
        return TaskParameters(np.broadcast_to(np.eye(3), (n_frames, 3, 3)), b, available, n_steps=n_steps), t
    angle = 0.1 * t[:, None] + phase[:, 0]
    A = np.broadcast_to(np.eye(3), (n_steps, n_frames, 3, 3)).copy()
    A[..., 1, 1], A[..., 1, 2], A[..., 2, 1], A[..., 2, 2] = (
        np.cos(angle), -np.sin(angle), np.sin(angle), np.cos(angle)
    )
    return TaskParameters(A, b, available), t


def assert_same(fast, slow) -> None:
    assert type(fast) is type(slow)
    for name in ("A", "b", "available", "pose_covariance"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name


@pytest.mark.parametrize("motion", ["static", "constant_velocity"])
@pytest.mark.parametrize("online", [False, True])
def test_a_long_occluded_scene_is_filled_as_before(motion, online):
    task, t = occluded(0, 20_000, 6)
    kwargs = dict(motion=motion, online=online, times=t)
    assert_same(fill_gaps(task, **kwargs), reference_fill_gaps(task, **kwargs))


@pytest.mark.parametrize("motion", ["static", "constant_velocity"])
@pytest.mark.parametrize("online", [False, True])
@pytest.mark.parametrize("seed", [1, 2])
def test_rotating_frames_given_noise_and_every_sighting_are_filled_as_before(motion, online, seed):
    task, t = occluded(seed, 3000, 4, rotating=True)
    kwargs = dict(motion=motion, online=online, times=t, process_noise=[0.0, 0.3, 1e-3, 2.0])
    if motion == "constant_velocity":
        kwargs.update(measurement_noise=1e-6, velocity_noise=0.2, history=None if seed == 1 else 7)
    assert_same(fill_gaps(task, **kwargs), reference_fill_gaps(task, **kwargs))


def test_a_demonstration_with_step_times_is_filled_as_before():
    task, t = occluded(3, 2000, 3)
    data = np.column_stack([t, np.cos(t), np.sin(t)])
    demo = Demonstration(data, task.A, task.b, task.available)
    for motion in ("static", "constant_velocity"):
        assert_same(fill_gaps(demo, motion=motion), reference_fill_gaps(demo, motion=motion))
        bare = TaskParameters(task.A, task.b, task.available)  # times: the step index
        assert_same(fill_gaps(bare, motion=motion), reference_fill_gaps(bare, motion=motion))
