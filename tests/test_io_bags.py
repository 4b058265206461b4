"""``workbench.io.import_bags`` on real bags written by rosbags (ROS 1, ROS 2 sqlite3 and mcap).

Every expected value comes from the pick-and-place demonstrator's ground truth (the true tool path
at its published stamps, the true object poses, the stamps it published) or from hand-built
streams with an analytic motion, never from the importer.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workbench.io import import_bags
from workbench.io.bag_writing import TFStream, write_tf_bag
from workbench.tasks import pick_place as pp

FORMATS = ("ros2-sqlite3", "ros2-mcap", "ros1")


@pytest.fixture(scope="module")
def recordings():
    return pp.generate(3, seed=11)


@pytest.fixture(scope="module")
def bags(recordings, tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return {fmt: pp.write_recordings(root / fmt, recordings, fmt) for fmt in FORMATS}


def _true_pose7(scene, name):
    position, rotation = scene.pose(name)
    return (*position, *rotation.as_quat(canonical=True, scalar_first=True))


def _expected_cup_seen(rec, times, gap=None):
    """Slow re-derivation from the stamps the demonstrator published: the cup is observed at a
    time when one of its messages lies within ``gap`` (2.5 median periods by default)."""
    stamps = rec.camera_times[rec.cup_seen]
    if gap is None:
        gap = 2.5 * np.median(np.diff(stamps))
    return np.array([np.min(np.abs(stamps - t)) <= gap + 1e-9 for t in times])


@pytest.mark.parametrize("fmt", FORMATS)
def test_tool_path_and_frame_poses_through_static_and_dynamic_links(bags, recordings, fmt):
    ds = import_bags(bags[fmt], tool="tool", frames=pp.FRAMES)
    assert ds.frame_names == pp.FRAMES and ds.output_names == ("x", "y", "z")
    assert ds.output_units == ("m", "m", "m") and ds.task is None and ds.n_demos == 3
    assert ds.meta["sources"] == [str(p) for p in bags[fmt]]
    for demo, pose, rec in zip(ds.demos, ds.poses, recordings, strict=True):
        # the tool: base -> tool (100 Hz) composed with the static world -> base
        np.testing.assert_allclose(demo.data[:, 0], rec.tool_times, atol=1e-9)
        np.testing.assert_allclose(demo.data[:, 1:], rec.tool_positions, atol=1e-9)
        for j, name in enumerate(pp.FRAMES):
            # cup and box: camera -> object (30 Hz) composed with the static world -> camera
            position, rotation = rec.scene.pose(name)
            seen = demo.available[:, j]
            A, b = demo.A[seen, j], demo.b[seen, j]
            np.testing.assert_allclose(A[:, 1:, 1:], np.broadcast_to(rotation.as_matrix(), (len(A), 3, 3)),
                                       atol=1e-9)
            np.testing.assert_allclose(A[:, 0], np.broadcast_to([1, 0, 0, 0], (len(A), 4)), atol=0)
            np.testing.assert_allclose(A[:, 1:, 0], 0, atol=0)
            np.testing.assert_allclose(b, np.broadcast_to([0, *position], (len(b), 4)), atol=1e-9)
            np.testing.assert_allclose(pose[name], _true_pose7(rec.scene, name), atol=1e-9)


def test_availability_follows_the_tracker_gaps(bags, recordings):
    ds = import_bags(bags["ros2-sqlite3"], tool="tool", frames=pp.FRAMES)
    for m, (demo, rec) in enumerate(zip(ds.demos, recordings, strict=True)):
        t = demo.data[:, 0]
        np.testing.assert_array_equal(demo.available[:, 1], _expected_cup_seen(rec, t))
        start, stop = rec.dropout
        assert not demo.available[(t > start + 0.1) & (t < stop - 0.1), 1].any()
        assert demo.available[(t < start - 0.01) | (t > stop + 0.01), 1].all()
        assert demo.available[:, [0, 2]].all()  # the base is static, the box never lost
        windows = ds.unobserved_windows()[m]["cup"]
        assert len(windows) == 1
        assert start < windows[0][0] < start + 0.1 and stop - 0.1 < windows[0][1] < stop


def test_unobserved_steps_carry_no_pose(bags):
    """The importer marks a lost frame NaN; the model stores the identity and 0 there (its
    documented placeholder), so no held or interpolated pose of the cup is kept in its gap."""
    ds = import_bags(bags["ros2-mcap"], tool="tool", frames=pp.FRAMES)
    for demo in ds.demos:
        hidden = ~demo.available[:, 1]
        assert hidden.any()
        np.testing.assert_array_equal(demo.A[hidden, 1], np.broadcast_to(np.eye(4), (hidden.sum(), 4, 4)))
        np.testing.assert_array_equal(demo.b[hidden, 1], 0.0)


def test_max_gap_sets_how_far_a_sample_may_be(bags, recordings):
    tight = import_bags(bags["ros1"], tool="tool", frames=pp.FRAMES, max_gap=0.012)
    loose = import_bags(bags["ros1"], tool="tool", frames=pp.FRAMES, max_gap=0.8)
    for demo, rec in zip(tight.demos, recordings, strict=True):
        expected = _expected_cup_seen(rec, demo.data[:, 0], gap=0.012)
        np.testing.assert_array_equal(demo.available[:, 1], expected)
        assert 0.2 < expected.mean() < 0.9  # about a third of the 100 Hz steps have a 30 Hz sample near
    for demo in loose.demos:  # every dropout (at most 1.1 s) is bridged
        assert demo.available.all()


def test_rate_resamples_onto_a_uniform_grid(bags, recordings):
    ds = import_bags(bags["ros2-sqlite3"], tool="tool", frames=pp.FRAMES, rate=40.0)
    for demo, rec in zip(ds.demos, recordings, strict=True):
        t = demo.data[:, 0]
        n = int(np.floor(rec.tool_times[-1] * 40.0 + 1e-9)) + 1
        np.testing.assert_allclose(t, np.arange(n) / 40.0, atol=1e-12)
        # linear interpolation between 100 Hz samples of a minimum-jerk path: well under 0.1 mm
        np.testing.assert_allclose(demo.data[:, 1:], rec.scene.tool_position(t), atol=1e-4)
        np.testing.assert_array_equal(demo.available[:, 1], _expected_cup_seen(rec, t))


def _turntable_streams(start_ns: int, rate: float, duration: float, omega: np.ndarray, velocity: np.ndarray):
    """world -> table (dynamic: rotating at ``omega`` rad/s, moving at ``velocity``), table -> object
    (static offset), world -> tool (dynamic, 100 Hz, standing still)."""
    t = np.arange(int(duration * rate) + 1) / rate
    stamps = start_ns + np.round(t * 1e9).astype(np.int64)
    tool_t = np.arange(int(duration * 100) + 1) / 100
    tool_stamps = start_ns + np.round(tool_t * 1e9).astype(np.int64)
    return [
        TFStream("/tf", "world", "table", stamps, np.outer(t, velocity),
                 Rotation.from_rotvec(np.outer(t, omega)).as_quat()),
        TFStream("/tf_static", "table", "object", stamps[:1], np.array([[0.3, -0.1, 0.2]]),
                 Rotation.from_euler("xyz", [0.3, -0.2, 0.5]).as_quat()[None]),
        TFStream("/tf", "world", "tool", tool_stamps, np.tile([0.1, 0.2, 0.3], (len(tool_t), 1)),
                 np.tile([0.0, 0.0, 0.0, 1.0], (len(tool_t), 1))),
    ]


@pytest.mark.parametrize("fmt", ["ros2-mcap", "ros1"])
def test_rotations_are_slerped_and_composed_with_static_links(tmp_path, fmt):
    """A turntable at constant angular and linear velocity sampled at 10 Hz: slerp and linear
    interpolation between its samples are exact, so the 100 Hz object pose is the analytic one."""
    omega, velocity = np.array([0.2, -0.5, 1.1]), np.array([0.05, 0.02, -0.01])
    path = tmp_path / ("turntable.bag" if fmt == "ros1" else "turntable")
    write_tf_bag(path, _turntable_streams(1_600_000_000 * 10**9, 10.0, 2.0, omega, velocity), fmt)
    ds = import_bags([path], tool="tool", frames=["object"], rate=100.0)
    demo = ds.demos[0]
    t = demo.data[:, 0]
    table = Rotation.from_rotvec(np.outer(t, omega))
    offset = Rotation.from_euler("xyz", [0.3, -0.2, 0.5])
    expected_position = np.outer(t, velocity) + table.apply([0.3, -0.1, 0.2])
    np.testing.assert_allclose(demo.b[:, 0, 1:], expected_position, atol=1e-9)
    np.testing.assert_allclose(demo.A[:, 0, 1:, 1:], (table * offset).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(demo.data[:, 1:], np.broadcast_to([0.1, 0.2, 0.3], (len(t), 3)), atol=1e-12)
    assert demo.available.all() and len(t) == 201


def _held_out_rmse(model, recordings) -> float:
    """Mean over held-out scenes of the RMSE (metres) between the reproduction for the scene's
    true frames and the demonstrator's true path."""
    errors = []
    for rec in recordings:
        rep = model.reproduce(rec.tool_times, rec.scene.task_parameters(len(rec.tool_times)))
        errors.append(np.sqrt(np.mean(np.sum((rep.mean - rec.tool_positions) ** 2, axis=1))))
    return float(np.mean(errors))


def test_a_model_trained_on_imported_bags_reproduces_held_out_scenes_as_well_as_the_ground_truth(tmp_path):
    """Tolerance: the imported set's held-out RMSE within 10 % + 1 mm of the ground-truth set's
    (the bags carry 0.5 mm / 0.3 degree tracking noise and availability widened by the gap
    margin); both well below the RMSE of the mean training path, which ignores the frames."""
    from workbench.model import TPGMM

    recordings = pp.generate(11, seed=3, noise=pp.DEFAULT_NOISE)
    train, held = recordings[:8], recordings[8:]
    bags = pp.write_recordings(tmp_path, train, "ros2-mcap")
    imported = import_bags(bags, tool="tool", frames=pp.FRAMES, rate=50.0)
    truth = pp.ground_truth_demoset(train, rate=50.0)
    rmse_imported = _held_out_rmse(TPGMM(n_components=6, tol=1e-4).fit(imported.demos), held)
    rmse_truth = _held_out_rmse(TPGMM(n_components=6, tol=1e-4).fit(truth.demos), held)
    n = min(len(r.tool_times) for r in recordings)
    mean_path = np.mean([r.tool_positions[:n] for r in train], axis=0)
    rmse_mean_path = np.mean([np.sqrt(np.mean(np.sum((mean_path - r.tool_positions[:n]) ** 2, axis=1)))
                              for r in held])
    assert abs(rmse_imported - rmse_truth) <= 0.1 * rmse_truth + 1e-3
    assert rmse_imported < 0.6 * rmse_mean_path and rmse_truth < 0.6 * rmse_mean_path


def test_an_imported_set_saves_and_loads_with_its_3d_poses(bags, tmp_path):
    from workbench.io import load_dataset, save_dataset

    ds = import_bags(bags["ros2-mcap"], tool="tool", frames=pp.FRAMES, rate=20.0)
    back = load_dataset(save_dataset(tmp_path / "pick.npz", ds))
    assert back.content_sha256() == ds.content_sha256()
    assert back.poses == ds.poses and all(len(p) == 7 for pose in back.poses for p in pose.values())
    assert back.output_units == ("m", "m", "m") and back.meta["tool"] == "tool"
    assert back.reference_yaws() == {}  # 3D poses have no planar yaw


def test_demoset_poses_are_planar_or_3d():
    from workbench.model import Demonstration
    from workbench.tasks.demoset import DemoSet

    demo = Demonstration(np.zeros((2, 4)), np.eye(4)[None], np.zeros((1, 4)), name="d")
    for pose, ok in (((1, 2, 0.5), True), ((1, 2, 3, 1, 0, 0, 0), True), ((1, 2, 3, 1, 0), False)):
        if ok:
            DemoSet([demo], ("f",), ("x", "y", "z"), ("m",) * 3, poses=[{"f": pose}])
        else:
            with pytest.raises(ValueError, match=r"must be 3 finite numbers \(x, y, yaw\) or 7"):
                DemoSet([demo], ("f",), ("x", "y", "z"), ("m",) * 3, poses=[{"f": pose}])


def test_a_world_frame_below_the_root_is_walked_backwards(bags, recordings):
    """With the camera as the world, the tool goes camera -> world (inverted) -> base -> tool."""
    ds = import_bags(bags["ros2-mcap"][:1], tool="tool", frames=("cup", "box"), world="camera")
    rec, demo = recordings[0], ds.demos[0]
    inverse = pp.CAMERA_ROTATION.inv()
    expected = inverse.apply(rec.tool_positions - pp.CAMERA_POSITION)
    np.testing.assert_allclose(demo.data[:, 1:], expected, atol=1e-9)
    position, rotation = rec.scene.pose("cup")
    seen = demo.available[:, 0]
    n = int(seen.sum())
    expected = np.broadcast_to(inverse.apply(position - pp.CAMERA_POSITION), (n, 3))
    np.testing.assert_allclose(demo.b[seen, 0, 1:], expected, atol=1e-9)
    expected = np.broadcast_to((inverse * rotation).as_matrix(), (n, 3, 3))
    np.testing.assert_allclose(demo.A[seen, 0, 1:, 1:], expected, atol=1e-9)


def test_the_registered_ros1_tf_type_is_the_one_ros_publishes():
    """ROS 1 noetic's type store lacks tf2_msgs; the registered definition must hash to the md5
    that `rosbag info` shows for tf2_msgs/TFMessage in real ROS 1 recordings."""
    from workbench.io.bags import tf_typestore

    _, md5 = tf_typestore(ros1=True).generate_msgdef("tf2_msgs/msg/TFMessage")
    assert md5 == "94810edda583a504dfda3829e70d7eec"
