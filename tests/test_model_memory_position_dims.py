"""fill_gaps' ``position_dims``: only the frame origin's position is estimated and uncertain; a
heading offset (an angle, which turns with the frame's rotation) is held from the same sighting as
``A``, with no variance. Expected values: the same problem without the heading column (the filter
runs per position axis), and the sighting's own numbers."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.model import TaskParameters, fill_gaps
from workbench.session import Session


def _moving_frame(seed: int = 4, N: int = 60) -> tuple[TaskParameters, np.ndarray]:
    """Frame 1 wanders in (x, y) and turns (its heading offset in column 3 follows its yaw);
    unseen at steps 20-34 and from 50 on. Returns the task and the times."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 3.0, N)
    b = np.zeros((N, 2, 4))
    b[:, 1, 1:3] = np.cumsum(rng.normal(scale=0.01, size=(N, 2)), axis=0) + [0.4, -0.2]
    b[:, 1, 3] = np.cumsum(rng.normal(scale=0.05, size=N))
    available = np.ones((N, 2), dtype=bool)
    available[20:35, 1] = available[50:, 1] = False
    return TaskParameters(np.broadcast_to(np.eye(4), (N, 2, 4, 4)), b, available), t


@pytest.mark.parametrize("motion", ["static", "constant_velocity"])
@pytest.mark.parametrize("online", [False, True])
def test_the_heading_is_held_and_the_positions_are_filled_as_without_it(motion, online):
    task, t = _moving_frame()
    filled = fill_gaps(task, motion=motion, online=online, times=t, position_dims=(1, 2))
    planar = TaskParameters(task.A[..., :3, :3], task.b[..., :3], task.available)
    reference = fill_gaps(planar, motion=motion, online=online, times=t)
    np.testing.assert_allclose(filled.b[..., :3], reference.b, rtol=0, atol=1e-15)
    np.testing.assert_allclose(filled.pose_covariance[..., :3, :3], reference.pose_covariance, atol=1e-15)
    assert not filled.pose_covariance[..., 3, :].any() and not filled.pose_covariance[..., :, 3].any()
    # the heading of a filled step is its nearest sighting's (online: the last one), like A
    heading = filled.b[:, 1, 3]
    np.testing.assert_array_equal(heading[20:35] if online else heading[20:28], task.b[19, 1, 3])
    if not online:
        np.testing.assert_array_equal(heading[28:35], task.b[35, 1, 3])
    np.testing.assert_array_equal(heading[50:], task.b[49, 1, 3])


def test_default_position_dims_are_every_dimension_but_time():
    task, t = _moving_frame()
    every = fill_gaps(task, times=t, position_dims=(1, 2, 3))
    np.testing.assert_array_equal(fill_gaps(task, times=t).pose_covariance, every.pose_covariance)


@pytest.mark.parametrize("dims", [(), (0, 1), (1, 1), (1, 4), (1.5,)])
def test_bad_position_dims_are_refused(dims):
    task, t = _moving_frame()
    with pytest.raises(ValueError, match="position_dims must be"):
        fill_gaps(task, times=t, position_dims=dims)


def test_the_dust_tasks_remembered_frame_has_no_variance_on_its_angle():
    """The dust task's outputs are x, y, z (positions) and the broom angle (data dimension 4)."""
    session = Session()
    session.set_remember("dust_1", True)
    session.set_observation_window("dust_1", 0.0, 3.0)
    memory = session.memory
    j = session.frame_names.index("dust_1")
    held = memory.held[:, j]
    assert held.any()
    cov = memory.task.pose_covariance[held, j]
    assert (cov[:, 1, 1] > 0).all() and (cov[:, 3, 3] > 0).all()
    assert not cov[:, 4, :].any() and not cov[:, :, 4].any()
