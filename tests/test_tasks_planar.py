"""The task description: the dust task as one instance, and planar tasks inferred from data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench import io
from workbench.model import Demonstration
from workbench.tasks import dust
from workbench.tasks.demoset import DemoSet
from workbench.tasks.planar import infer_planar_task, task_for, with_task
from workbench.tasks.task import Task


def _rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def test_dust_task_frames_are_the_planar_frame_of_the_paper():
    # A = blockdiag(1, R_z(yaw), 1), b = [0, x, y, table height, yaw] (DESIGN.md), by hand
    A, b = dust.TASK.frame_transform("dust_1", (0.5, -0.2, 0.7))
    expected_A = np.eye(5)
    expected_A[1:3, 1:3] = _rotation(0.7)
    assert np.array_equal(A, expected_A)
    assert np.array_equal(b, [0.0, 0.5, -0.2, dust.TABLE_HEIGHT, 0.7])
    assert dust.TASK.frame_names == dust.FRAME_NAMES
    assert dust.TASK.movable_frames == ("dust_pan", "dust_1", "dust_2")
    assert dust.TASK.workspace == (dust.TABLE_X, dust.TABLE_Y)


def test_dust_task_parameters_are_bit_identical_to_planar_frames():
    t = np.linspace(0.0, 10.0, 7)
    poses = {"dust_pan": (0.45, -0.38, -1.57), "dust_1": (0.55, 0.25, 0.4), "dust_2": (0.78, -0.05, -0.3)}
    task = dust.task_parameters(poses, t)
    for j, name in enumerate(dust.FRAME_NAMES[1:], start=1):
        A, b = dust.planar_frame(*poses[name])
        assert np.array_equal(task.A[0, j], A) and np.array_equal(task.b[0, j], b)
    assert np.array_equal(task.A[0, 0], np.eye(5)) and not task.b[0, 0].any()


def test_task_json_round_trip_is_equal():
    for task in (dust.TASK, infer_planar_task(_pbdlib_demoset())):
        again = Task.from_json(task.to_json())
        assert again == task
        A, b = task.frame_transform(task.frame_names[-1], (0.1, 0.2, 0.3))
        A2, b2 = again.frame_transform(task.frame_names[-1], (0.1, 0.2, 0.3))
        assert np.array_equal(A, A2) and np.array_equal(b, b2)


def test_malformed_task_description_is_a_value_error():
    bad = dust.TASK.to_json()
    del bad["workspace"]
    with pytest.raises(ValueError, match="task description"):
        Task.from_json(bad)


@pytest.mark.parametrize("shape", ["singular", "nan"])
def test_a_frame_shape_that_is_not_invertible_is_refused_when_the_task_is_described(shape):
    """A task's frames are a rotation times the frame's shape, so their condition number is the
    shape's: checked once, when the task is made (a task file or an inferred task), not per drag."""
    bad = dust.TASK.to_json()
    d = dust.TASK.dim
    matrix = np.eye(d)
    matrix[2, 2] = 0.0 if shape == "singular" else np.nan
    bad["frames"][1]["shape"] = matrix.tolist()
    with pytest.raises(ValueError, match="shape of frame 'dust_pan' must be finite and invertible"):
        Task.from_json(bad)


def test_task_parameters_of_a_scaled_and_reflected_frame_pass_the_full_checks():
    """What ``task_parameters`` builds without recomputing condition numbers is what the
    checking constructor accepts, with the same arrays (Data02's frames are scaled and reflected)."""
    from workbench.model import TaskParameters

    task = infer_planar_task(_pbdlib_demoset())
    poses = {name: (0.1 * j, -0.2, 2.5 * j) for j, name in enumerate(task.frame_names)}
    made = task.task_parameters(poses, np.linspace(0.0, 1.0, 7))
    checked = TaskParameters(made.A, made.b, made.available)
    for name in ("A", "b", "available"):
        np.testing.assert_array_equal(getattr(made, name), getattr(checked, name))
    assert any(not np.allclose(np.abs(np.linalg.det(A)), 1.0) for A in made.A[0])  # scaled


def _pbdlib_demoset() -> DemoSet:
    return io.load_dataset(pbdlib_file("Data02.mat"), time_scale=0.1)


def test_data02_is_inferred_with_its_scale_and_reflection_kept():
    demoset = _pbdlib_demoset()
    task = infer_planar_task(demoset)
    assert task.kind == "planar" and task.frame_names == ("frame_1", "frame_2")
    assert task.movable_frames == task.frame_names and task.heading_dim is None
    assert task.position_dims == (0, 1)
    # frame 1 of Data02 is sqrt(0.1) R(0); frame 2 a reflection scaled by sqrt(0.1) (det -0.1)
    shape_1 = np.asarray(task.frame("frame_1").shape)
    assert shape_1[1:, 1:] == pytest.approx(math.sqrt(0.1) * np.eye(2))
    shape_2 = np.asarray(task.frame("frame_2").shape)
    assert np.linalg.det(shape_2[1:, 1:]) == pytest.approx(-0.1)
    # moving frame 2 keeps its scale and reflection: A = R(yaw) S
    A, b = task.frame_transform("frame_2", (0.3, -0.1, 0.5))
    assert A[1:, 1:] == pytest.approx(_rotation(0.5) @ shape_2[1:, 1:])
    assert np.linalg.det(A[1:, 1:]) == pytest.approx(-0.1)
    assert b == pytest.approx([0.0, 0.3, -0.1])
    # every demonstration's frames are rebuilt exactly from the poses read off them
    for demo in demoset.demos:
        poses = task.poses_of(demo.A[0], demo.b[0])
        rebuilt = task.task_parameters(poses, demo.data[:, 0])
        assert np.abs(rebuilt.A - demo.A).max() < 1e-12 and np.abs(rebuilt.b - demo.b).max() < 1e-12
    # default poses: the first demonstration's; time axis: its time column
    assert task.default_poses["frame_1"] == pytest.approx((-0.8, -0.8, 0.0))
    assert task.time_range == pytest.approx((0.001, 0.2)) and task.n_steps == 200


def test_inferred_workspace_holds_the_demonstrations_and_frames_with_a_margin():
    demoset = _pbdlib_demoset()
    (x0, x1), (y0, y1) = infer_planar_task(demoset).workspace
    points = np.concatenate(
        [d.data[:, 1:3] for d in demoset.demos] + [d.b[:, :, 1:3].reshape(-1, 2) for d in demoset.demos]
    )
    assert x0 < points[:, 0].min() and points[:, 0].max() < x1
    assert y0 < points[:, 1].min() and points[:, 1].max() < y1


def test_the_dust_data_without_its_task_infers_z_and_the_broom_heading():
    # the bundled set, stripped of its stored task: x, y, z positions and the angle as heading
    bundled = io.load_dataset()
    bare = DemoSet(bundled.demos, bundled.frame_names, bundled.output_names, bundled.output_units)
    task = infer_planar_task(bare)
    assert task.position_dims == (0, 1, 2) and task.heading_dim == 3
    for demo, poses in zip(bundled.demos, bundled.poses, strict=True):
        read = task.poses_of(demo.A[0], demo.b[0])
        for name in ("dust_pan", "dust_1", "dust_2"):
            assert read[name][:2] == pytest.approx(poses[name][:2])
            turn = math.remainder(read[name][2] - poses[name][2], 2 * math.pi)
            assert turn == pytest.approx(0.0, abs=1e-12)


def _demo_with_frame(A: np.ndarray, b: np.ndarray, n: int = 5, d: int = 3) -> Demonstration:
    data = np.column_stack([np.linspace(0, 1, n), np.zeros((n, d - 1))])
    frames_A = np.stack([np.eye(d), A])
    frames_b = np.stack([np.zeros(d), b])
    return Demonstration(data, frames_A, frames_b)


def _set(*demos: Demonstration) -> DemoSet:
    d = demos[0].dim
    return DemoSet(list(demos), ("a", "b"), tuple(f"x{i}" for i in range(d - 1)), ("",) * (d - 1))


def test_a_shear_is_refused_naming_the_frame_and_demonstration():
    shear = np.eye(3)
    shear[1, 2] = 0.5
    with pytest.raises(ValueError, match=r"frame 'b' of demonstration 0 has a shear"):
        infer_planar_task(_set(_demo_with_frame(shear, np.zeros(3))))


def test_a_frame_that_transforms_time_is_refused():
    A = np.eye(3)
    A[0, 0] = 2.0
    with pytest.raises(ValueError, match=r"frame 'b' of demonstration 1 transforms time"):
        infer_planar_task(_set(_demo_with_frame(np.eye(3), np.zeros(3)), _demo_with_frame(A, np.zeros(3))))


def test_a_frame_whose_scale_changes_between_demonstrations_is_refused():
    A = np.eye(3)
    A[1:, 1:] *= 2.0
    with pytest.raises(ValueError, match=r"frame 'b' of demonstration 1 differs from demonstration 0"):
        infer_planar_task(_set(_demo_with_frame(np.eye(3), np.zeros(3)), _demo_with_frame(A, np.zeros(3))))


def test_too_many_outputs_are_refused():
    with pytest.raises(ValueError, match="2 to 4 outputs"):
        infer_planar_task(_set(_demo_with_frame(np.eye(6), np.zeros(6), d=6)))


def test_task_for_prefers_the_stored_task_and_with_task_fills_poses():
    bundled = io.load_dataset()
    assert task_for(bundled) is bundled.task and bundled.task.kind == "dust"
    demoset = with_task(_pbdlib_demoset())
    assert demoset.task.kind == "planar"
    second = demoset.demos[1]
    read = demoset.task.poses_of(second.A[0], second.b[0])
    assert demoset.poses[1]["frame_2"] == pytest.approx(read["frame_2"])


def test_a_saved_inferred_set_reads_back_with_the_same_task(tmp_path):
    demoset = with_task(_pbdlib_demoset())
    path = io.save_dataset(tmp_path / "data02.npz", demoset)
    again = io.load_dataset(path)
    assert again.task == demoset.task
    assert all(np.array_equal(a.data, b.data) for a, b in zip(again.demos, demoset.demos, strict=True))
