"""The dust-sweeping task: frame builder, angle branches, task parameters and the seeded demonstrator."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.io import load_dataset
from workbench.model import TPGMM
from workbench.tasks import dust

RNG = np.random.default_rng(12345)


# -- frames --------------------------------------------------------------------------------------


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0, np.pi, 5.5])
def test_planar_frame_is_a_rotation_about_z_with_time_and_angle_rows_fixed(yaw):
    A, b = dust.planar_frame(0.4, -0.2, yaw)
    assert A.shape == (5, 5) and b.shape == (5,)
    spatial = A[1:4, 1:4]
    np.testing.assert_allclose(spatial.T @ spatial, np.eye(3), atol=1e-12)
    assert np.linalg.det(spatial) == pytest.approx(1.0)
    np.testing.assert_array_equal(A[0], [1, 0, 0, 0, 0])
    np.testing.assert_array_equal(A[4], [0, 0, 0, 0, 1])
    np.testing.assert_array_equal(A[3], [0, 0, 0, 1, 0])
    np.testing.assert_allclose(b, [0.0, 0.4, -0.2, dust.TABLE_HEIGHT, yaw])
    # The frame's x axis points along yaw.
    np.testing.assert_allclose(A[1:3, 1], [np.cos(yaw), np.sin(yaw)], atol=1e-12)


def test_planar_frame_local_global_round_trip_and_meaning():
    A, b = dust.planar_frame(0.5, 0.1, np.pi / 2, z=0.05)
    xi = RNG.normal(size=(50, 5))
    local = np.linalg.solve(A, (xi - b)[..., None])[..., 0]
    np.testing.assert_allclose(local @ A.T + b, xi, atol=1e-12)
    # A point 0.1 m along the frame's axis, 0.02 m above it, broom turned with it, at t = 3.
    point = np.array([3.0, 0.5, 0.2, 0.07, np.pi / 2 + 0.1])
    np.testing.assert_allclose(np.linalg.solve(A, point - b), [3.0, 0.1, 0.0, 0.02, 0.1], atol=1e-12)


def test_planar_frame_rejects_non_finite_pose():
    with pytest.raises(ValueError, match="finite"):
        dust.planar_frame(0.1, np.nan, 0.0)


def test_nearest_angle_branch_across_plus_minus_pi():
    assert dust.nearest_angle_branch(-3.1, 3.1) == pytest.approx(-3.1 + 2 * np.pi)
    assert dust.nearest_angle_branch(3.1, -3.1) == pytest.approx(3.1 - 2 * np.pi)
    assert dust.nearest_angle_branch(0.3 + 4 * np.pi, 0.0) == pytest.approx(0.3)
    assert dust.nearest_angle_branch(0.3, 0.0) == 0.3
    yaw = RNG.uniform(-20, 20, size=500)
    reference = RNG.uniform(-20, 20, size=500)
    branch = dust.nearest_angle_branch(yaw, reference)
    assert branch.shape == yaw.shape
    assert np.all(np.abs(branch - reference) <= np.pi + 1e-12)
    turns = (branch - yaw) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)


def test_nearest_angle_branch_of_single_numbers_is_that_of_arrays():
    """A pose's yaw (two floats) takes a shortcut past numpy: same branch, exact halves included
    (``k`` rounds half to even in both)."""
    yaw = RNG.uniform(-20, 20, size=300)
    reference = RNG.uniform(-20, 20, size=300)
    for period in (2 * np.pi, np.pi):
        arrays = dust.nearest_angle_branch(yaw, reference, period)
        pairs = zip(yaw, reference, strict=True)
        singles = [dust.nearest_angle_branch(float(y), float(r), period) for y, r in pairs]
        np.testing.assert_array_equal(singles, arrays)
    for k in (0.5, 1.5, 2.5, -0.5):  # (reference - yaw) / period exactly k
        assert dust.nearest_angle_branch(0.0, k * 2.0, 2.0) == 2.0 * float(np.round(k))
    assert np.isnan(dust.nearest_angle_branch(float("nan"), 0.0))  # passed on, as arrays do
    assert dust.nearest_angle_branch(0.0, float("inf")) == float("inf")


def test_nearest_angle_branch_with_half_turn_symmetry():
    assert dust.nearest_angle_branch(0.4 + np.pi, 0.4, period=np.pi) == pytest.approx(0.4)
    assert dust.nearest_angle_branch(2.0, 0.0, period=np.pi) == pytest.approx(2.0 - np.pi)


def test_dust_area_turned_half_a_turn_is_the_same_task_but_the_pan_is_not():
    t = np.linspace(0, 10, 20)
    poses = dust.default_poses()
    task = dust.task_parameters(poses, t)
    for name in ("dust_1", "dust_2", "dust_pan"):
        x, y, yaw = poses[name]
        for turn in (np.pi, -np.pi, 3 * np.pi):
            turned = dust.task_parameters({**poses, name: (x, y, yaw + turn)}, t)
            same = np.allclose(turned.A, task.A, atol=1e-12) and np.allclose(turned.b, task.b, atol=1e-12)
            assert same == (name != "dust_pan"), (name, turn)
        full_turn = dust.task_parameters({**poses, name: (x, y, yaw + 2 * np.pi)}, t)
        np.testing.assert_allclose(full_turn.b, task.b, atol=1e-12)


# -- task parameters -----------------------------------------------------------------------------


def test_default_poses_robot_fixed_and_targets_on_the_table():
    poses = dust.default_poses()
    assert tuple(poses) == dust.FRAME_NAMES
    assert poses["robot"] == (0.0, 0.0, 0.0)
    for name in dust.FRAME_NAMES[1:]:
        x, y, _ = poses[name]
        assert dust.TABLE_X[0] <= x <= dust.TABLE_X[1] and dust.TABLE_Y[0] <= y <= dust.TABLE_Y[1]


def test_task_parameters_shapes_robot_identity_and_availability():
    t = np.linspace(0, 10, 50)
    poses = dust.default_poses()
    window = (t >= 2) & (t <= 6)
    task = dust.task_parameters(poses, t, {"dust_2": False, "dust_pan": window})
    assert task.A.shape == (50, 4, 5, 5) and task.b.shape == (50, 4, 5)
    np.testing.assert_array_equal(task.A[:, 0], np.broadcast_to(np.eye(5), (50, 5, 5)))
    np.testing.assert_array_equal(task.b[:, 0], 0.0)
    np.testing.assert_array_equal(task.available[:, 0], True)
    np.testing.assert_array_equal(task.available[:, 3], False)
    np.testing.assert_array_equal(task.available[:, 1], window)
    np.testing.assert_array_equal(task.available[:, 2], True)
    A, b = dust.planar_frame(*poses["dust_1"])
    np.testing.assert_allclose(task.A[7, 2], A)
    np.testing.assert_allclose(task.b[7, 2], b)


def test_task_parameters_chooses_the_branch_nearest_the_reference():
    t = np.linspace(0, 10, 5)
    poses = dict(dust.default_poses(), dust_1=(0.5, 0.2, -3.0))
    task = dust.task_parameters(poses, t, reference_yaws={"dust_1": 3.0})
    assert task.b[0, 2, 4] == pytest.approx(-3.0 + 2 * np.pi)
    # Turning a frame steadily past +-180 degrees moves its angle steadily (no jump of 2 pi).
    yaws = np.linspace(np.pi - 0.3, np.pi + 0.3, 13)
    wrapped = (yaws + np.pi) % (2 * np.pi) - np.pi  # what a tracker reports
    angles = [
        dust.task_parameters(dict(poses, dust_1=(0.5, 0.2, y)), t, reference_yaws={"dust_1": 3.0}).b[0, 2, 4]
        for y in wrapped
    ]
    np.testing.assert_allclose(angles, yaws, atol=1e-12)


def test_reproduction_does_not_spin_when_a_frame_is_turned_a_full_turn(fitted):
    model, demoset = fitted
    t = np.linspace(0, 10, 100)
    reference = demoset.reference_yaws()
    base = dict(dust.default_poses(), dust_1=(0.5, 0.25, 0.3))
    reps = [
        model.reproduce(t, dust.task_parameters(dict(base, dust_1=(0.5, 0.25, yaw)), t, None, reference))
        for yaw in (0.3, 0.3 + 2 * np.pi, 0.3 - 2 * np.pi)
    ]
    for rep in reps[1:]:
        np.testing.assert_allclose(rep.mean, reps[0].mean, atol=1e-9)
    assert np.all(np.abs(np.diff(reps[0].mean[:, 3])) < 0.3)  # angle changes smoothly


def test_task_parameters_bad_input():
    t = np.linspace(0, 10, 5)
    poses = dust.default_poses()
    with pytest.raises(ValueError, match="robot frame is fixed"):
        dust.task_parameters(poses, t, {"robot": False})
    with pytest.raises(ValueError, match="robot frame is fixed"):
        dust.task_parameters(dict(poses, robot=(0.1, 0, 0)), t)
    with pytest.raises(ValueError, match="unknown frame"):
        dust.task_parameters(dict(poses, dust_3=(0, 0, 0)), t)
    with pytest.raises(ValueError, match="three numbers"):
        dust.task_parameters(dict(poses, dust_1=(0.1, 0.2)), t)
    with pytest.raises(ValueError, match="no pose given for 'dust_2'"):
        dust.task_parameters({k: v for k, v in poses.items() if k != "dust_2"}, t)
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        dust.task_parameters(poses, t, {"dust_1": np.ones(4, dtype=bool)})
    with pytest.raises(ValueError, match="boolean"):
        dust.task_parameters(poses, t, {"dust_1": np.ones(5)})
    with pytest.raises(ValueError, match="1-D"):
        dust.task_parameters(poses, np.zeros((2, 2)))
    # A frame that is never observed needs no pose.
    task = dust.task_parameters({k: v for k, v in poses.items() if k != "dust_2"}, t, {"dust_2": False})
    assert not task.available[:, 3].any()


# -- demonstrator --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def demoset():
    return dust.generate_dataset(n=6, seed=0)


@pytest.fixture(scope="module")
def fitted(demoset):
    return TPGMM(n_components=6, random_state=0).fit(demoset.demos), demoset


def test_demonstrations_shapes_and_time(demoset):
    assert demoset.n_demos == 6
    for demo in demoset.demos:
        assert demo.data.shape == (dust.N_STEPS, 5)
        assert demo.A.shape == (dust.N_STEPS, 4, 5, 5) and demo.available.shape == (dust.N_STEPS, 4)
        np.testing.assert_allclose(demo.data[:, 0], np.linspace(0, dust.DURATION, dust.N_STEPS))
        assert np.all(np.isfinite(demo.data))


def test_demonstrations_are_deterministic_for_a_seed():
    a = dust.generate_demonstrations(3, seed=7)
    b = dust.generate_demonstrations(3, seed=7)
    c = dust.generate_demonstrations(3, seed=8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.data, y.data)
        np.testing.assert_array_equal(x.b, y.b)
        np.testing.assert_array_equal(x.available, y.available)
    assert not np.allclose(a[0].data, c[0].data)
    assert not np.allclose(a[0].data, a[1].data)


def test_demonstrations_start_from_nearly_the_same_pose_near_the_robot(demoset):
    starts = np.array([demo.data[0, 1:] for demo in demoset.demos])
    offset = np.abs(starts - dust.START_POSE)
    assert offset[:, :3].max() < 0.02 and offset[:, 3].max() < 0.1
    assert np.all(np.linalg.norm(starts[:, :2], axis=1) < 0.35)  # within reach near the base
    assert np.ptp(starts[:, :2], axis=0).max() < 0.04


def test_targets_are_random_apart_and_on_the_table(demoset):
    poses = np.array([[p[name] for name in dust.TARGET_NAMES] for p in demoset.poses])  # (M, 3, 3)
    assert np.ptp(poses[:, :, :2], axis=0).min() > 0.04  # positions vary between demos
    assert np.ptp(poses[:, :, 2], axis=0).min() > 0.3  # so do yaws
    for name, column in zip(dust.TARGET_NAMES, poses.transpose(1, 0, 2), strict=True):
        assert np.all(np.abs(column[:, 2] - dust.NOMINAL_POSES[name][2]) <= dust.YAW_RANGE)
    for pose in poses:
        gaps = np.linalg.norm(pose[:, None, :2] - pose[None, :, :2], axis=2)
        assert gaps[np.triu_indices(3, 1)].min() >= dust.MIN_SEPARATION


def test_broom_visits_each_target_in_order_on_the_table_along_its_axis(demoset):
    for demo, pose in zip(demoset.demos, demoset.poses, strict=True):
        t, xy, z, angle = demo.data[:, 0], demo.data[:, 1:3], demo.data[:, 3], demo.data[:, 4]
        visits = []
        for name in dust.TARGET_NAMES:
            x, y, yaw = pose[name]
            distance = np.linalg.norm(xy - [x, y], axis=1)
            on_table = z < dust.TABLE_HEIGHT + dust.CONTACT_HEIGHT + 0.01
            n = int(np.argmin(np.where(on_table, distance, np.inf)))
            visits.append(t[n])
            assert distance[n] < 0.015, name
            assert abs(angle[n] - yaw) < 0.08, name  # broom along the target's principal axis
            # The stroke runs along the axis: on the table near the target the broom moves along yaw.
            stroke = (distance < 0.06) & on_table
            stroke &= np.abs(t - t[n]) < 1.0
            motion = np.diff(xy[stroke], axis=0)
            along = np.abs(motion @ [np.cos(yaw), np.sin(yaw)]).sum()
            across = np.abs(motion @ [-np.sin(yaw), np.cos(yaw)]).sum()
            assert along > 3 * across, name
        assert visits == sorted(visits)
        # Lifted while travelling between the two dust areas, resting in the pan at the end.
        between = (t > visits[0] + 0.9) & (t < visits[1] - 0.9)
        assert z[between].max() > dust.TABLE_HEIGHT + 0.09
        assert np.linalg.norm(xy[-1] - pose["dust_pan"][:2]) < 0.015


def test_motion_is_smooth(demoset):
    dt = dust.DURATION / (dust.N_STEPS - 1)
    for demo in demoset.demos:
        speed = np.linalg.norm(np.diff(demo.data[:, 1:4], axis=0), axis=1) / dt
        assert speed.max() < 0.8  # m/s, a calm human-like movement
        assert (
            np.abs(np.diff(demo.data[:, 4])).max() / dt < 6.0
        )  # rad/s, turning up to 170 degrees in a second


def test_local_motion_is_consistent_in_each_target_frame_around_its_phase(demoset):
    """What the model needs: seen from a target, the demos agree near that target's time."""
    t = demoset.demos[0].data[:, 0]
    phases = {"robot": 0.3, "dust_1": 3.2, "dust_2": 6.2, "dust_pan": 9.6}
    for name, when in phases.items():
        j = dust.FRAME_NAMES.index(name)
        n = int(np.argmin(np.abs(t - when)))
        local = np.array([demo.local()[n, :, 1:] for demo in demoset.demos])  # (M, P, 4)
        spread = local.std(axis=0)  # (P, 4)
        assert spread[j, :3].max() < 0.025 and spread[j, 3] < 0.06, name
        others = [k for k in range(4) if k != j]
        assert spread[others, :2].max(axis=1).min() > 1.5 * spread[j, :2].max(), name


def test_fitted_model_importance_goes_robot_dust1_dust2_pan(fitted):
    model, demoset = fitted
    t = np.linspace(0, 10, 200)
    importance = np.mean(
        [
            model.reproduce(t, dust.task_parameters(p, t, None, demoset.reference_yaws())).importance
            for p in demoset.poses
        ],
        axis=0,
    )
    order = [dust.FRAME_NAMES.index(name) for name in ("robot", "dust_1", "dust_2", "dust_pan")]
    peak_times = [t[np.argmax(importance[:, j])] for j in order]
    assert peak_times == sorted(peak_times)
    for when, j in zip((0.3, 3.0, 6.1, 9.5), order, strict=True):
        n = int(np.argmin(np.abs(t - when)))
        assert importance[n, j] > 0.8


# -- occlusions ----------------------------------------------------------------------------------


def test_occlusions_give_available_false_exactly_where_asked():
    demos = dust.generate_demonstrations(
        3, seed=1, occlusions={0: [("dust_2", 2.0, 4.0), ("dust_pan", 9.0, 10.0)], 2: [("dust_1", 0, 1)]}
    )
    t = demos[0].data[:, 0]
    expected = np.ones((3, len(t), 4), dtype=bool)
    expected[0, (t >= 2) & (t <= 4), 3] = False
    expected[0, t >= 9, 1] = False
    expected[2, t <= 1, 2] = False
    np.testing.assert_array_equal([demo.available for demo in demos], expected)
    # Occlusions change what the camera sees, not the movement.
    plain = dust.generate_demonstrations(3, seed=1, occlusions=None)
    for a, b in zip(demos, plain, strict=True):
        np.testing.assert_array_equal(a.data, b.data)


def test_default_occlusions_of_the_bundled_set(demoset):
    occluded = [m for m, demo in enumerate(demoset.demos) if not demo.available.all()]
    assert len(occluded) >= 2
    seen = np.any([demo.available.any(axis=0) for demo in demoset.demos], axis=0)
    assert seen.all()
    assert all(demo.available[:, 0].all() for demo in demoset.demos)
    for m, windows in dust.DEFAULT_OCCLUSIONS.items():
        t = demoset.demos[m].data[:, 0]
        for name, t0, t1 in windows:
            hidden = ~demoset.demos[m].available[:, dust.FRAME_NAMES.index(name)]
            np.testing.assert_array_equal(hidden, (t >= t0) & (t <= t1))


def test_occlusion_bad_input():
    with pytest.raises(ValueError, match="robot frame is always observed"):
        dust.generate_demonstrations(2, occlusions={0: [("robot", 0, 1)]})
    with pytest.raises(ValueError, match="unknown frame"):
        dust.generate_demonstrations(2, occlusions={0: [("dust_9", 0, 1)]})
    with pytest.raises(ValueError, match="t0 <= t1"):
        dust.generate_demonstrations(2, occlusions={0: [("dust_1", 3, 1)]})
    with pytest.raises(ValueError, match="does not exist"):
        dust.generate_demonstrations(2, occlusions={5: [("dust_1", 0, 1)]})
    with pytest.raises(ValueError, match="never observed"):
        dust.generate_demonstrations(1, occlusions={0: [("dust_1", 0, 10)]})
    with pytest.raises(ValueError, match="positive integer"):
        dust.generate_demonstrations(0)
    # The default occlusions are dropped for demonstrations beyond n.
    assert len(dust.generate_demonstrations(1)) == 1


# -- the bundled set -----------------------------------------------------------------------------


def test_bundled_set_equals_its_regeneration(demoset):
    bundled = load_dataset()
    assert bundled.frame_names == dust.FRAME_NAMES
    assert bundled.output_names == dust.OUTPUT_NAMES and bundled.output_units == dust.OUTPUT_UNITS
    assert bundled.n_demos == 6
    for a, b in zip(bundled.demos, demoset.demos, strict=True):
        np.testing.assert_allclose(a.data, b.data, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.A, b.A, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.b, b.b, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(a.available, b.available)
    for p, q in zip(bundled.poses, demoset.poses, strict=True):
        assert p.keys() == q.keys()
        np.testing.assert_allclose([p[k] for k in p], [q[k] for k in q], rtol=0, atol=1e-12)
    assert bundled.meta["seed"] == 0 and bundled.meta["n"] == 6
