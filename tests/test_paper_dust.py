"""The paper's qualitative results (section III-B) on the bundled dust data, K = 6 as in the paper.

Each threshold comes from a statement of the paper or from the task's geometry, not from what the
model happens to give:

- a dust area is an ellipse with semi-axes ``DUST_AXES`` (0.07 x 0.035 m, as drawn by the
  workbench); the broom *reaches* it when its head is inside the ellipse and on the table, i.e.
  nearer the contact height than the travel height (``z < (CONTACT_HEIGHT + LIFT_HEIGHT) / 2``);
- the broom ends *in the pan* when its last position is within the pan stroke's length
  (``PAN_STROKE_LENGTH``) of the pan's origin, where the demonstrator's stroke ends;
- the phase that *visits* a dust area is read from the demonstration itself (the steps where the
  demonstrated broom reaches it), the robot's phase is before the first visit and the pan's after
  the last; a frame's importance must peak in its phase (give or take one sampling step);
- a hidden frame's importance is exactly 0 (eq 8 over ``V_n`` only).
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.io import load_dataset
from workbench.model import TPGMM, TaskParameters
from workbench.tasks.dust import (
    CONTACT_HEIGHT,
    FRAME_NAMES,
    LIFT_HEIGHT,
    PAN_STROKE_LENGTH,
    STROKE_HALF_LENGTH,
    DustSweepDemonstrator,
    task_parameters,
)

ROBOT, PAN, DUST_1, DUST_2 = range(4)
DUST_AXES = (0.07, 0.035)  # semi-axes of a dust area (m); the long one is its principal axis
ON_TABLE = (CONTACT_HEIGHT + LIFT_HEIGHT) / 2  # broom head nearer the table than the travel height
STEP = 10.0 / 199  # sampling step of the 200-step movements (s)


@pytest.fixture(scope="module")
def dataset():
    return load_dataset()


@pytest.fixture(scope="module")
def model(dataset):
    return TPGMM(n_components=6).fit(dataset.demos)


def reproduce(model, demo, hidden=()):
    available = np.ones((demo.n_steps, 4), bool)
    for j in hidden:
        available[:, j] = False
    return model.reproduce(demo.data[:, 0], TaskParameters(demo.A, demo.b, available))


def position_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS distance between the x, y, z of two ``(T, >=3)`` trajectories (m)."""
    return float(np.sqrt(((a[:, :3] - b[:, :3]) ** 2).sum(1).mean()))


def in_dust_area(trajectory: np.ndarray, pose) -> np.ndarray:
    """``(T,)`` bool: the broom head (``trajectory (T, >=3)``: x, y, z) is on the dust area."""
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = trajectory[:, 0] - x, trajectory[:, 1] - y
    along, across = c * dx + s * dy, -s * dx + c * dy
    inside = (along / DUST_AXES[0]) ** 2 + (across / DUST_AXES[1]) ** 2 <= 1.0
    return inside & (trajectory[:, 2] < ON_TABLE)


def phases(t: np.ndarray, demonstrated: np.ndarray, poses) -> dict[int, tuple[float, float]]:
    """The time window of each frame's phase, from a demonstration of these poses."""
    visit = {j: t[in_dust_area(demonstrated, poses[FRAME_NAMES[j]])] for j in (DUST_1, DUST_2)}
    assert all(v.size for v in visit.values()), "the demonstration must visit both dust areas"
    return {
        ROBOT: (t[0], visit[DUST_1].min()),
        DUST_1: (visit[DUST_1].min(), visit[DUST_1].max()),
        DUST_2: (visit[DUST_2].min(), visit[DUST_2].max()),
        PAN: (visit[DUST_2].max(), t[-1]),
    }


def assert_task_done(rep, poses, hidden=()) -> None:
    """The broom reaches each observed dust area on the table and ends in the pan."""
    for name in ("dust_1", "dust_2"):
        if FRAME_NAMES.index(name) not in hidden:
            assert in_dust_area(rep.mean, poses[name]).any(), f"the broom never reaches {name}"
    if PAN not in hidden:
        end = np.linalg.norm(rep.mean[-1, :2] - np.asarray(poses["dust_pan"][:2]))
        assert end < PAN_STROKE_LENGTH, f"the broom ends {end:.3f} m from the pan"


def assert_importance_peaks_in_each_frames_phase(rep, window) -> None:
    peak = rep.t[np.argmax(rep.importance, axis=0)]
    for j, (start, stop) in window.items():
        assert start - STEP <= peak[j] <= stop + STEP, (
            f"{FRAME_NAMES[j]} importance peaks at {peak[j]:.2f} s, outside its phase "
            f"{start:.2f}..{stop:.2f} s"
        )


def test_bundled_set_is_the_papers_setting(dataset):
    """Six demonstrations, four frames, some frames occluded during demonstrations (section III)."""
    assert dataset.frame_names == FRAME_NAMES
    assert len(dataset.demos) == 6
    assert sum(not demo.available.all() for demo in dataset.demos) >= 2


def test_reproductions_do_the_task_and_follow_their_own_demonstration_fig4(dataset, model):
    """'The reproduced data follows reasonably the trajectory and the orientation of the broom':
    the task is done, and each reproduction is closer to its own demonstration than to any other
    (it follows the frames, not an average)."""
    for m, demo in enumerate(dataset.demos):
        rep = reproduce(model, demo)
        assert_task_done(rep, dataset.poses[m])
        rmse = [position_rmse(rep.mean, other.data[:, 1:]) for other in dataset.demos]
        assert int(np.argmin(rmse)) == m


def test_broom_is_along_the_dust_areas_principal_axis_when_on_it_fig4(dataset, model):
    """The broom sweeps along a dust area's principal axis. Bound: the angle at which a stroke of
    STROKE_HALF_LENGTH (0.04 m) from the centre would leave the ellipse (56 degrees)."""
    half = STROKE_HALF_LENGTH
    a, b = DUST_AXES
    limit = np.arcsin(np.sqrt((1 - (half / a) ** 2) / ((half / b) ** 2 - (half / a) ** 2)))
    assert np.degrees(limit) == pytest.approx(56, abs=1)
    for m, demo in enumerate(dataset.demos):
        rep = reproduce(model, demo)
        for name in ("dust_1", "dust_2"):
            on = in_dust_area(rep.mean, dataset.poses[m][name])
            error = np.angle(np.exp(2j * (rep.mean[on, 3] - dataset.poses[m][name][2]))) / 2  # mod pi
            assert np.abs(error).max() < limit


def test_importance_moves_robot_dust1_dust2_pan_fig4(dataset, model):
    """'The first frame is the most important in the beginning of the movement, then gradually' the
    dust areas and the pan: each frame's importance peaks in the phase that visits it."""
    for m, demo in enumerate(dataset.demos):
        rep = reproduce(model, demo)
        window = phases(demo.data[:, 0], demo.data[:, 1:], dataset.poses[m])
        assert_importance_peaks_in_each_frames_phase(rep, window)


@pytest.mark.parametrize("hidden", [DUST_1, DUST_2])
def test_missing_dust_frame_has_zero_importance_and_lowers_precision_fig5_fig8(dataset, model, hidden):
    """Fig. 5: 'the importance of the missing frame is always 0'; Fig. 8: the movement 'is retrieved
    less precisely' around the missing frame's phase: every step of that phase loses more
    precision than any step of the pan phase, where the missing dust area plays no role."""
    demo = dataset.demos[0]
    full = reproduce(model, demo)
    missing = reproduce(model, demo, hidden=[hidden])
    np.testing.assert_array_equal(missing.importance[:, hidden], 0.0)
    np.testing.assert_allclose(missing.importance.sum(1), 1.0)
    window = phases(demo.data[:, 0], demo.data[:, 1:], dataset.poses[0])
    t = full.t
    drop = full.log_precision - missing.log_precision
    in_phase = (t >= window[hidden][0]) & (t <= window[hidden][1])
    in_pan_phase = t > window[PAN][0]
    assert drop[in_phase].min() > 0.0
    assert drop[in_phase].min() > drop[in_pan_phase].max()
    assert_task_done(missing, dataset.poses[0], hidden=[hidden])  # 'appropriate motions'


def test_only_robot_frame_gives_an_average_movement_fig9(dataset, model):
    """Fig. 9: with only the robot frame 'an appropriate average movement': closer to the mean of
    the demonstrations than to any one of them, and all importance on the robot frame."""
    demo = dataset.demos[0]
    rep = reproduce(model, demo, hidden=[PAN, DUST_1, DUST_2])
    np.testing.assert_allclose(rep.importance[:, ROBOT], 1.0)
    mean_demo = np.mean([d.data[:, 1:4] for d in dataset.demos], axis=0)
    to_mean = position_rmse(rep.mean, mean_demo)
    to_each = [position_rmse(rep.mean, d.data[:, 1:]) for d in dataset.demos]
    assert to_mean < min(to_each)


def test_generalises_to_new_frame_poses_fig6(dataset, model):
    """Fig. 6: new poses (a demonstrator seed not used for training): the task is done, the
    importance peaks in each frame's phase (read from the demonstrator's own movement for those
    poses), and the reproduction is closer to that movement than the frame-blind average is."""
    demonstrator = DustSweepDemonstrator(seed=123)  # not the training seed
    for _ in range(4):
        poses = demonstrator.sample_poses()
        truth = demonstrator.demonstrate(poses, ())
        t = truth.data[:, 0]
        rep = model.reproduce(t, task_parameters(poses, t, reference_yaws=dataset.reference_yaws()))
        assert_task_done(rep, poses)
        assert_importance_peaks_in_each_frames_phase(rep, phases(t, truth.data[:, 1:], poses))
        robot_only = task_parameters(
            poses, t, available={"dust_pan": False, "dust_1": False, "dust_2": False},
            reference_yaws=dataset.reference_yaws(),
        )
        blind = model.reproduce(t, robot_only)
        assert position_rmse(rep.mean, truth.data[:, 1:]) < position_rmse(blind.mean, truth.data[:, 1:])


def test_new_poses_with_a_missing_frame_fig7(dataset, model):
    """Fig. 7: new poses with dust 2 unseen: its importance is 0 and the broom still reaches dust 1
    and ends in the pan."""
    demonstrator = DustSweepDemonstrator(seed=321)
    poses = demonstrator.sample_poses()
    t = np.linspace(0, 10, 200)
    task = task_parameters(poses, t, available={"dust_2": False}, reference_yaws=dataset.reference_yaws())
    rep = model.reproduce(t, task)
    np.testing.assert_array_equal(rep.importance[:, DUST_2], 0.0)
    assert_task_done(rep, poses, hidden=[DUST_2])
