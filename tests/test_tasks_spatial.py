"""Spatial (SE(3)) task frames: pose <-> (A, b), roll/pitch/yaw, inference, files."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _spatial import demoset, rot_x, rot_y, rot_z, scene, turned_about_z
from scipy.spatial.transform import Rotation

from workbench import io
from workbench.model import Demonstration
from workbench.tasks.demoset import DemoSet
from workbench.tasks.planar import task_for, with_task
from workbench.tasks.spatial import SpatialTask, infer_spatial_task, pose_from_rpy, rpy_of
from workbench.tasks.task import Task


def test_a_quarter_turn_about_x_is_the_hand_built_frame():
    task = infer_spatial_task(demoset())
    h = math.sqrt(0.5)
    A, b = task.frame_transform("cup", (0.1, -0.2, 0.3, h, h, 0.0, 0.0))
    expected = np.eye(4)
    expected[1:, 1:] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    np.testing.assert_allclose(A, expected, atol=1e-15)
    assert np.array_equal(b, [0.0, 0.1, -0.2, 0.3])


@pytest.mark.parametrize("seed", range(5))
def test_pose_to_frame_and_back_agrees_with_scipy(seed):
    task = infer_spatial_task(demoset())
    rng = np.random.default_rng(seed)
    q = Rotation.random(random_state=seed).as_quat(scalar_first=True)
    q = q if q[0] >= 0 else -q
    pose = (*rng.uniform(-1, 1, 3), *q)
    A, b = task.frame_transform("box", pose)
    np.testing.assert_allclose(A[1:, 1:], Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=1e-14)
    assert np.array_equal(A[0], [1, 0, 0, 0]) and np.array_equal(A[:, 0], [1, 0, 0, 0])
    np.testing.assert_allclose(b, [0.0, *pose[:3]], atol=0)
    back = task.poses_of(np.stack([A, A]), np.stack([b, b]))["box"]
    np.testing.assert_allclose(back, pose, atol=1e-14)


def test_roll_pitch_yaw_are_extrinsic_xyz():
    roll, pitch, yaw = 0.3, -0.5, 1.2
    pose = pose_from_rpy(0.0, 0.0, 0.0, roll, pitch, yaw)
    expected = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)
    task = infer_spatial_task(demoset())
    A, _ = task.frame_transform("cup", pose)
    np.testing.assert_allclose(A[1:, 1:], expected, atol=1e-14)
    np.testing.assert_allclose(rpy_of(pose), (roll, pitch, yaw), atol=1e-14)
    # a turn about the vertical only is the planar yaw
    np.testing.assert_allclose(rpy_of(pose_from_rpy(0, 0, 0, 0, 0, 0.7)), (0, 0, 0.7), atol=1e-15)


def test_further_outputs_are_left_alone():
    task = infer_spatial_task(demoset(extra=2))
    assert task.dim == 6 and task.position_dims == (0, 1, 2)
    A, b = task.frame_transform("cup", pose_from_rpy(0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    assert np.array_equal(A[4:, 4:], np.eye(2)) and not A[1:4, 4:].any() and not A[4:, 1:4].any()
    assert not b[4:].any()


def test_inference_reads_the_hand_built_frames():
    ds = demoset()
    task = task_for(ds)
    assert isinstance(task, SpatialTask) and task.kind == "spatial"
    assert task.frame_names == ("cup", "box") and task.heading_dim is None
    for name, (R, p) in scene(0).items():
        pose = task.default_poses[name]
        np.testing.assert_allclose(pose[:3], p, atol=1e-15)
        np.testing.assert_allclose(Rotation.from_quat(pose[3:], scalar_first=True).as_matrix(), R, atol=1e-14)
        assert pose[3] >= 0
    # the task parameters at each demonstration's poses are its frames
    filled = with_task(ds)
    for m, demo in enumerate(ds.demos):
        frames = task.task_parameters(filled.poses[m], demo.data[:, 0])
        np.testing.assert_allclose(frames.A, demo.A, atol=1e-14)
        np.testing.assert_allclose(frames.b, demo.b, atol=1e-15)
    # the workspace holds every demonstration and frame
    data = np.concatenate([d.data for d in ds.demos])
    (x0, x1), (y0, y1) = task.workspace
    z0, z1 = task.height_range
    assert x0 < data[:, 1].min() and data[:, 1].max() < x1 and z0 < data[:, 3].min() and data[:, 3].max() < z1


def test_a_set_with_3d_poses_gets_a_spatial_task_even_if_its_rotations_are_planar():
    ds = turned_about_z(demoset(poses=True))
    assert isinstance(task_for(ds), SpatialTask)
    # the same frames without 3D poses infer as before
    assert task_for(turned_about_z(ds, keep_poses=False)).kind == "planar"


def test_a_set_that_is_neither_planar_nor_3d_says_both():
    base = demoset(n=2)
    demos = []
    for demo in base.demos:
        A = demo.A.copy()
        A[:, 0, 1:4, 1:4] = np.diag([1.0, 2.0, 1.0])  # a stretch: neither a rotation nor planar
        demos.append(Demonstration(demo.data, A, demo.b, demo.available))
    ds = DemoSet(demos, base.frame_names, base.output_names, base.output_units)
    with pytest.raises(ValueError, match=r"shear or unequal scales.*nor is it a 3D task.*not a rotation"):
        task_for(ds)


def test_bad_spatial_poses_are_refused():
    task = infer_spatial_task(demoset())
    with pytest.raises(ValueError, match="7 finite numbers"):
        task.frame_transform("cup", (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="non-zero norm"):
        task.frame_transform("cup", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="7 finite numbers"):
        task.task_parameters({"cup": (0, 0, 0, 1, 0, 0, float("nan"))}, np.zeros(1))


def test_saved_3d_set_loads_with_its_task(tmp_path):
    ds = with_task(demoset(poses=True))
    path = io.save_dataset(tmp_path / "spatial.npz", ds)
    again = io.load_dataset(path)
    assert isinstance(again.task, SpatialTask) and again.task == ds.task
    assert again.poses == ds.poses
    for a, b in zip(again.demos, ds.demos, strict=True):
        assert np.array_equal(a.A, b.A) and np.array_equal(a.b, b.b)
    assert Task.from_json(ds.task.to_json()) == ds.task
    # saved without a task, it is inferred again on load
    bare = demoset(poses=True)
    again = io.load_dataset(io.save_dataset(tmp_path / "bare.npz", bare))
    assert again.task is None and task_for(again) == task_for(bare)


def test_a_planar_task_description_without_a_height_range_still_loads():
    planar = task_for(turned_about_z(demoset(n=2), 0.2, keep_poses=False))
    description = planar.to_json()
    assert planar.kind == "planar" and "height_range" not in description
    assert Task.from_json(description) == planar
