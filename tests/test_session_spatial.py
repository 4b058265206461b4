"""A Session on a 3D task: moving frames along some coordinates, planar refusals, the reproduction's
response to a move in z, teaching, novelty, the robot run and a recording's replay."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _spatial import demoset, rot_x, rot_y, rot_z
from scipy.spatial.transform import Rotation

from workbench import io, recording
from workbench.session import Session


@pytest.fixture(scope="module")
def path(tmp_path_factory):
    return io.save_dataset(tmp_path_factory.mktemp("spatial") / "spatial.npz", demoset(poses=True))


@pytest.fixture
def s(path) -> Session:
    return Session(dataset=path, n_components=3, use_cache=False)


def _R(pose) -> np.ndarray:
    return Rotation.from_quat(pose[3:7], scalar_first=True).as_matrix()


def test_poses_are_7_tuples_of_the_first_demonstration(s):
    assert s.task.kind == "spatial" and s.task.pose_coordinates == ("x", "y", "z", "roll", "pitch", "yaw")
    first = demoset().demos[0]
    for j, name in enumerate(s.frame_names):
        pose = s.poses[name]
        assert len(pose) == 7 and pose[3] >= 0
        np.testing.assert_allclose(pose[:3], first.b[0, j, 1:4], atol=1e-15)
        np.testing.assert_allclose(_R(pose), first.A[0, j, 1:4, 1:4], atol=1e-14)


def test_moving_only_z_keeps_everything_else_bit_for_bit(s):
    before = s.poses["cup"]
    s.move_frame("cup", z=before[2] + 0.03)
    after = s.poses["cup"]
    assert after[2] == before[2] + 0.03
    assert after[:2] == before[:2] and after[3:] == before[3:]
    assert s.poses["box"] == s.task.default_poses["box"]


def test_moving_only_roll_keeps_pitch_yaw_and_position(s):
    before = s.poses["box"]
    roll, pitch, yaw = Rotation.from_quat(before[3:], scalar_first=True).as_euler("xyz")
    s.move_frame("box", roll=0.5)
    after = s.poses["box"]
    assert after[:3] == before[:3]
    np.testing.assert_allclose(_R(after), rot_z(yaw) @ rot_y(pitch) @ rot_x(0.5), atol=1e-13)
    s.move_frame("box", x=before[0] + 0.01, yaw=-0.25)
    again = s.poses["box"]
    assert again[0] == before[0] + 0.01 and again[1:3] == before[1:3]
    np.testing.assert_allclose(_R(again), rot_z(-0.25) @ rot_y(pitch) @ rot_x(0.5), atol=1e-13)


def test_a_whole_quaternion_and_refusals(s):
    h = math.sqrt(0.5)
    s.move_frame("cup", quaternion=(-h, -h, 0.0, 0.0))  # the same rotation, other sign
    assert s.poses["cup"][3:] == pytest.approx((h, h, 0.0, 0.0), abs=1e-15)
    n = len(s.events)
    z0, z1 = s.task.height_range
    with pytest.raises(ValueError, match=r"z must be in \["):
        s.move_frame("cup", z=z1 + 0.1)
    with pytest.raises(ValueError, match="either a quaternion or roll/pitch/yaw"):
        s.move_frame("cup", quaternion=(1, 0, 0, 0), roll=0.1)
    with pytest.raises(ValueError, match="non-zero norm"):
        s.move_frame("cup", quaternion=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="needs at least one of"):
        s.move_frame("cup")
    assert len(s.events) == n


@pytest.mark.parametrize("coordinate", ["z", "roll", "pitch"])
def test_a_planar_task_refuses_3d_coordinates_clearly(coordinate):
    s = Session(n_components=3)
    before = s.poses
    with pytest.raises(ValueError, match=rf"moves along x, y, yaw only, not {coordinate}"):
        s.move_frame("dust_1", x=0.5, **{coordinate: 0.1})
    with pytest.raises(ValueError, match="not quaternion"):
        s.move_frame("dust_1", quaternion=(1, 0, 0, 0))
    assert s.poses == before
    s.move_frame("dust_1", yaw=0.5)  # the planar moves work as before
    assert s.poses["dust_1"] == (*before["dust_1"][:2], 0.5)


def test_moving_every_frame_up_by_dz_lifts_the_reproduction_by_dz(s):
    """Each frame's Gaussians are translated by the frame's shift, and a product of Gaussians all
    translated by the same dz is translated by dz: the reproduction moves by exactly (0, 0, dz)."""
    before = s.reproduction.mean.copy()
    dz = 0.04
    for name in s.frame_names:
        s.move_frame(name, z=s.poses[name][2] + dz)
    shift = s.reproduction.mean - before
    np.testing.assert_allclose(shift, np.broadcast_to([0.0, 0.0, dz], shift.shape), atol=1e-9)


def test_moving_the_cup_in_z_moves_the_cup_phase_of_the_reproduction(path):
    """Where the cup frame dominates (the tool at the cup, mid-way) the reproduction follows most of
    the cup's lift (not all: the box frame still pulls, and a frame's product also shifts the time
    it is conditioned on); where the box dominates (the end) it hardly moves."""
    s = Session(dataset=path, n_components=4, use_cache=False)
    rep = s.reproduction
    cup, box = s.frame_names.index("cup"), s.frame_names.index("box")
    at_cup, at_box = int(np.argmax(rep.importance[:, cup])), int(np.argmax(rep.importance[:, box]))
    assert rep.importance[at_cup, cup] > 0.99 and rep.importance[at_box, box] > 0.99
    before = rep.mean.copy()
    dz = 0.05
    s.move_frame("cup", z=s.poses["cup"][2] + dz)
    shift = s.reproduction.mean - before
    assert 0.75 * dz < shift[at_cup, 2] <= dz
    assert abs(shift[at_box, 2]) < 0.25 * dz


def test_events_rebuild_the_same_state_in_a_fresh_session(s, path):
    s.move_frame("cup", z=s.poses["cup"][2] + 0.02, pitch=0.3)
    s.move_frame("box", x=s.poses["box"][0] - 0.02, yaw=1.0)
    fresh = Session(dataset=path, n_components=3, use_cache=False)
    for event in s.events:
        fresh.apply(event.name, event.args)
    assert fresh.poses == s.poses
    np.testing.assert_array_equal(fresh.reproduction.mean, s.reproduction.mean)


def test_teaching_a_3d_demonstration_uses_the_3d_frames(s):
    s.move_frame("cup", roll=0.2)
    t = np.linspace(0.0, 3.0, 30)
    samples = np.column_stack([t, 0.3 + 0.1 * t, 0.1 * np.sin(t), 0.3 - 0.05 * t])
    n = s.demoset.n_demos
    s.add_demonstration(samples)
    taught = s.demoset.demos[-1]
    assert s.demoset.n_demos == n + 1 and np.array_equal(taught.data, samples)
    for j, name in enumerate(s.frame_names):
        pose = s.poses[name]
        expected = np.broadcast_to(_R(pose), (30, 3, 3))
        np.testing.assert_allclose(taught.A[:, j, 1:4, 1:4], expected, atol=1e-14)
        assert np.array_equal(taught.b[:, j, 1:4], np.broadcast_to(pose[:3], (30, 3)))
    assert s.demoset.poses[-1] == s.poses
    with pytest.raises(ValueError, match=r"must be \(x, y, z, qw, qx, qy, qz\)"):
        s.add_demonstration(samples, poses={"cup": (0.1, 0.2, 0.3)})


def test_novelty_measures_3d_distances_and_says_why_headings_are_skipped(s):
    assert s.novelty.angles == () and "planar-only" in s.novelty.skipped
    cup, box = s.poses["cup"], s.poses["box"]
    z1 = s.task.height_range[1]
    s.move_frame("cup", z=z1)
    pair = s.novelty.pairs[0]
    assert pair.distance == pytest.approx(math.dist((*cup[:2], z1), box[:3]), abs=1e-12)
    demo_distances = [math.dist(p["cup"][:3], p["box"][:3]) for p in s.demoset.poses]
    assert (pair.low, pair.high) == pytest.approx((min(demo_distances), max(demo_distances)), abs=1e-12)


def test_the_robot_run_follows_a_3d_reproduction(s):
    s.move_frame("box", z=s.poses["box"][2] + 0.03)
    run = s.execute(dt=0.05)
    assert run.completed
    np.testing.assert_allclose(run.position[-1], s.reproduction.mean[-1], atol=0.02)


def test_a_recording_of_a_3d_session_replays(s, tmp_path):
    folder = recording.record(s, tmp_path)
    s.move_frame("cup", z=s.poses["cup"][2] + 0.02, roll=0.1)
    s.set_observation_window("box", 0.5, 2.5)
    s.set_time(1.5)
    recording.stop_recording(s)
    replayed = recording.replay(folder)
    assert replayed.poses == s.poses and replayed.windows == s.windows
    np.testing.assert_allclose(replayed.reproduction.mean, s.reproduction.mean, rtol=1e-10, atol=1e-12)


def test_the_tube_rings_are_the_1_sigma_ellipses_of_the_3x3_position_covariance(s):
    """Each ring lies across the path (normal to its direction) and is the 1-sigma ellipse of the
    full 3x3 position covariance projected on that plane: ``o^T (P Sigma P)^+ o = 1`` for every
    ring offset ``o``, ``P`` the projector on the plane."""
    from workbench.tube import TUBE_RING

    s.move_frame("cup", roll=0.4)  # a turned frame: a covariance with off-diagonal terms
    rep, tube = s.reproduction, s.tube
    rings = np.asarray(tube.vertices).reshape(len(rep.t), TUBE_RING, 3)
    checked = 0
    for n in range(1, len(rep.t) - 1, 7):
        direction = rep.mean[n + 1] - rep.mean[n - 1]
        if np.linalg.norm(direction) < 1e-3:
            continue  # (nearly) at rest: the ring's plane is the previous one's
        offsets = rings[n] - rep.mean[n]
        normal = np.cross(offsets[0], offsets[TUBE_RING // 4])
        normal /= np.linalg.norm(normal)  # the ring's own plane ...
        assert abs(np.dot(normal, direction / np.linalg.norm(direction))) > 0.95  # ... across the path
        np.testing.assert_allclose(offsets @ normal, 0.0, atol=1e-12)
        P = np.eye(3) - np.outer(normal, normal)
        form = np.einsum("ri,ij,rj->r", offsets, np.linalg.pinv(P @ rep.covariance[n] @ P), offsets)
        np.testing.assert_allclose(form, 1.0, rtol=1e-8)
        checked += 1
    assert checked >= 4
    off_diagonal = np.abs(rep.covariance[:, [0, 0, 1], [1, 2, 2]]).max()
    assert off_diagonal > 1e-3 * np.abs(rep.covariance[:, :3, :3]).max()


def test_the_cli_runs_a_3d_model_with_a_3d_pose(path, tmp_path, capsys):
    from workbench.cli import main

    model = tmp_path / "model.npz"
    assert main(["fit", str(path), "-k", "3", "--out", str(model)]) == 0
    session = Session(dataset=path, n_components=3, use_cache=False)
    x, y, z = session.poses["cup"][:3]
    session.move_frame("cup", x=x, y=y, z=z + 0.02, roll=0.1, pitch=-0.2, yaw=0.3)
    expected = session.execute()
    out = tmp_path / "run.npz"
    pose = f"cup={x!r},{y!r},{z + 0.02!r},0.1,-0.2,0.3"
    assert main(["execute", str(model), "--pose", pose, "--out", str(out)]) == 0
    with np.load(out) as arrays:
        np.testing.assert_allclose(arrays["position"], expected.position, atol=1e-9)
    assert main(["execute", str(model), "--pose", "cup=0,0,0", "--out", str(tmp_path / "bad.npz")]) == 2
    assert "expected 6 comma-separated numbers" in capsys.readouterr().err
