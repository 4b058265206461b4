"""Motion primitives of the demonstrator: minimum-jerk submovements and smooth noise."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.tasks.motion import minimum_jerk, smooth_noise, submovements


def test_minimum_jerk_profile():
    tau = np.linspace(-0.5, 1.5, 401)
    s = minimum_jerk(tau)
    assert s[tau <= 0].max() == 0.0 and s[tau >= 1].min() == 1.0
    assert minimum_jerk(np.array([0.5]))[0] == pytest.approx(0.5)
    assert np.all(np.diff(s) >= 0)
    h = 1e-4  # zero velocity and acceleration at both ends
    for end in (0.0, 1.0):
        around = minimum_jerk(np.array([end - h, end, end + h]))
        assert abs(around[2] - around[0]) / (2 * h) < 1e-6
        assert abs(around[2] - 2 * around[1] + around[0]) / h**2 < 1e-3


def test_submovements_superpose_to_the_sum_of_displacements():
    t = np.linspace(0, 4, 401)
    moves = [(0.5, 2.0, np.array([1.0, -2.0])), (1.5, 3.0, np.array([0.5, 0.5]))]
    out = submovements(t, [0.2, 0.1], moves)
    assert out.shape == (401, 2)
    np.testing.assert_allclose(out[t <= 0.5], np.broadcast_to([0.2, 0.1], ((t <= 0.5).sum(), 2)))
    np.testing.assert_allclose(out[-1], [1.7, -1.4])
    # Smooth: the velocity never jumps.
    velocity = np.diff(out, axis=0) / np.diff(t)[:, None]
    assert np.abs(np.diff(velocity, axis=0)).max() < 0.1  # peak speed is about 2.5
    with pytest.raises(ValueError, match="t0 < t1"):
        submovements(t, [0.0], [(1.0, 1.0, [1.0])])


def test_smooth_noise_scale_and_smoothness():
    rng = np.random.default_rng(0)
    noise = smooth_noise(rng, 20000, 2, (0.01, 0.1), width=6.0)
    assert noise.shape == (20000, 2)
    np.testing.assert_allclose(noise.std(axis=0), [0.01, 0.1], rtol=0.1)
    # Neighbouring steps are strongly correlated (low-frequency noise), unlike white noise.
    correlation = np.corrcoef(noise[:-1, 0], noise[1:, 0])[0, 1]
    assert correlation > 0.95
