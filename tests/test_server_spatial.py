"""The viser view of a task with 3D frames, over a real websocket on a real viser server: 6-DoF
gizmos, x, y, z, roll, pitch, yaw fields, a 3D path and flow tube, a camera on the whole scene."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _spatial import demoset
from scipy.spatial.transform import Rotation
from test_server import Connection, running_app

from workbench import io
from workbench.server.scene import camera_for
from workbench.session import Session


@pytest.fixture(scope="module")
def path(tmp_path_factory):
    return io.save_dataset(tmp_path_factory.mktemp("spatial") / "spatial.npz", demoset(poses=True))


@pytest.fixture(scope="module")
def app(path):
    with running_app(make_session=lambda: Session(dataset=path, n_components=3)) as application:
        yield application



def test_each_3d_frame_is_a_6_dof_gizmo_at_its_pose(conn: Connection) -> None:
    view, s = conn.view, conn.session
    assert set(view.scene.gizmos) == {"cup", "box"}
    for name, gizmo in view.scene.gizmos.items():
        assert gizmo.active_axes == (True, True, True) and not gizmo.disable_rotations
        np.testing.assert_allclose(gizmo.position, s.poses[name][:3], atol=1e-12)
        np.testing.assert_allclose(gizmo.wxyz, s.poses[name][3:], atol=1e-12)
    assert conn.client.wait_for(lambda: len(conn.client.messages("TransformControlsMessage")) == 2)
    for message in conn.client.messages("TransformControlsMessage"):
        assert list(message["props"]["active_axes"]) == [True, True, True]
    # the fields: x, y, z and roll, pitch, yaw (degrees, scipy's extrinsic xyz of the rotation)
    fields = view.frames.pose_fields["box"]
    assert [f.label for f in fields] == ["x [m]", "y [m]", "z [m]", "roll [deg]", "pitch [deg]", "yaw [deg]"]
    pose = s.poses["box"]
    rpy = np.degrees(Rotation.from_quat(pose[3:], scalar_first=True).as_euler("xyz"))
    np.testing.assert_allclose([f.value for f in fields], [*pose[:3], *rpy], atol=1e-3)


def test_the_path_and_tube_are_3d_and_the_camera_sees_everything(conn: Connection) -> None:
    view, s = conn.view, conn.session
    mean = s.reproduction.mean
    np.testing.assert_allclose(view.scene.trajectory.points[:, 0], mean[:-1], atol=1e-6)
    assert np.ptp(mean[:, 2]) > 0.1  # the path rises and falls: drawn at its own heights
    np.testing.assert_allclose(view.scene.tube.vertices, s.tube.vertices, atol=1e-6)
    # the camera looks at the centre of the demonstrations and frames and sees them all
    look_at, position = (np.asarray(v) for v in camera_for(s.task))
    points = np.concatenate([d.data[:, 1:4] for d in s.demoset.demos] + [
        np.array([p[:3] for p in s.poses.values()])
    ])
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    assert np.linalg.norm(look_at - centre) < 0.05
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    angles = [math.acos(np.clip(np.dot(forward, (p - position) / np.linalg.norm(p - position)), -1, 1))
              for p in points]
    assert max(angles) < math.radians(20.0)  # inside the 40-degree field of view
    # the demonstrations can be shown (faint) at their 3D positions
    view.overlays.show_demos.value = True
    conn.settle(lambda: view.scene.demos.visible)
    np.testing.assert_allclose(
        view.scene.demos.points[: len(s.demoset.demos[0].data) - 1, 0], s.demoset.demos[0].data[:-1, 1:4],
        atol=1e-6,
    )


def test_a_6_dof_drag_moves_the_frame_and_the_reproduction(conn: Connection) -> None:
    view, s = conn.view, conn.session
    before = s.reproduction.mean.copy()
    tube = view.scene.tube.vertices.copy()
    x, y, z = s.poses["cup"][:3]
    q = Rotation.from_euler("xyz", [0.3, -0.2, 0.5]).as_quat(scalar_first=True)
    target = (x + 0.02, y - 0.01, z + 0.04)
    conn.client.send_transform_update("/frames/cup", target, tuple(q), owner=conn.owner, phase="start")
    conn.client.send_transform_update("/frames/cup", target, tuple(q), owner=conn.owner, phase="end")
    conn.settle(lambda: s.poses["cup"][2] == pytest.approx(target[2]))
    pose = s.poses["cup"]
    np.testing.assert_allclose(pose[:3], target, atol=1e-12)
    np.testing.assert_allclose(pose[3:], q, atol=1e-12)
    assert not np.allclose(s.reproduction.mean, before)
    conn.settle(lambda: not np.allclose(view.scene.tube.vertices, tube))
    np.testing.assert_allclose(view.scene.trajectory.points[:, 0], s.reproduction.mean[:-1], atol=1e-6)
    np.testing.assert_allclose(view.scene.gizmos["cup"].wxyz, q, atol=1e-12)
    # a drag out of the height range is clamped to it
    z1 = s.task.height_range[1]
    high = (x, y, z1 + 1.0)
    conn.client.send_transform_update("/frames/cup", high, tuple(q), owner=conn.owner, phase="end")
    conn.settle(lambda: s.poses["cup"][2] == z1)


def test_typing_z_and_roll_moves_only_those(conn: Connection) -> None:
    view, s = conn.view, conn.session
    before = s.poses["box"]
    fields = view.frames.pose_fields["box"]
    assert fields[2].enter(f"{before[2] + 0.03:.4f}")
    conn.settle(lambda: s.poses["box"][2] != before[2])
    assert s.poses["box"][:2] == before[:2] and s.poses["box"][3:] == before[3:]
    pitch, yaw = Rotation.from_quat(before[3:], scalar_first=True).as_euler("xyz")[1:]
    assert fields[3].enter("25")
    conn.settle(lambda: s.poses["box"][3:] != before[3:])
    rpy = Rotation.from_quat(s.poses["box"][3:], scalar_first=True).as_euler("xyz")
    np.testing.assert_allclose(rpy, (math.radians(25), pitch, yaw), atol=1e-12)
    np.testing.assert_allclose(view.scene.gizmos["box"].wxyz, s.poses["box"][3:], atol=1e-12)
