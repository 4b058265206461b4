"""The paper's qualitative results (section III-B), as measured assertions on the bundled dust data.

Thresholds were measured on the bundled set with K = 6 (values in the comments) and given margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.io import load_dataset
from workbench.model import TPGMM, TaskParameters
from workbench.tasks.dust import FRAME_NAMES, DustSweepDemonstrator, task_parameters

ROBOT, PAN, DUST_1, DUST_2 = range(4)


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


def test_bundled_set_is_the_papers_setting(dataset):
    assert dataset.frame_names == FRAME_NAMES
    assert len(dataset.demos) == 6
    assert sum(not demo.available.all() for demo in dataset.demos) >= 2


def test_reproduces_the_demonstrations_fig4(dataset, model):
    for demo in dataset.demos:
        rep = reproduce(model, demo)
        err = rep.mean - demo.data[:, 1:]
        rmse_position = np.sqrt((err[:, :3] ** 2).sum(1).mean())
        rmse_angle = np.sqrt((err[:, 3] ** 2).mean())
        assert rmse_position < 0.08  # measured 0.031 .. 0.052 m
        assert rmse_angle < 0.25  # measured 0.09 .. 0.16 rad


def test_importance_moves_robot_dust1_dust2_pan_fig4(dataset, model):
    for demo in dataset.demos:
        rep = reproduce(model, demo)
        peak = rep.t[np.argmax(rep.importance, axis=0)]
        assert peak[ROBOT] < 1.0  # measured 0
        assert 1.5 < peak[DUST_1] < 4.0  # measured 2.6 .. 2.9 s
        assert 4.5 < peak[DUST_2] < 7.0  # measured 5.9 .. 6.0 s
        assert peak[PAN] > 7.5  # measured 8.7 .. 9.0 s
        mean_time = (rep.importance * rep.t[:, None]).sum(0) / rep.importance.sum(0)
        assert mean_time[DUST_1] < mean_time[DUST_2] < mean_time[PAN]


@pytest.mark.parametrize(("hidden", "window"), [(DUST_1, (2.0, 4.0)), (DUST_2, (5.0, 7.0))])
def test_missing_dust_frame_has_zero_importance_and_lowers_precision_fig5_fig8(
    dataset, model, hidden, window
):
    demo = dataset.demos[0]
    full = reproduce(model, demo)
    missing = reproduce(model, demo, hidden=[hidden])
    np.testing.assert_array_equal(missing.importance[:, hidden], 0.0)
    np.testing.assert_allclose(missing.importance.sum(1), 1.0)
    drop = full.log_precision - missing.log_precision
    inside = (full.t >= window[0]) & (full.t < window[1])
    assert drop[inside].mean() > 3.0  # measured 7.6 .. 10 (log of |Sigma^-1|)
    assert drop[inside].mean() > 3 * drop[full.t > 8.0].mean()
    # the other frames take over the missing frame's role (its neighbours in time)
    assert missing.importance[inside].argmax(1).tolist().count(hidden) == 0


def test_only_robot_frame_gives_an_average_movement_fig9(dataset, model):
    demo = dataset.demos[0]
    rep = reproduce(model, demo, hidden=[PAN, DUST_1, DUST_2])
    np.testing.assert_allclose(rep.importance[:, ROBOT], 1.0)
    mean_demo = np.mean([d.data[:, 1:4] for d in dataset.demos], axis=0)
    to_mean = np.sqrt(((rep.mean[:, :3] - mean_demo) ** 2).sum(1).mean())
    to_each = [np.sqrt(((rep.mean[:, :3] - d.data[:, 1:4]) ** 2).sum(1).mean()) for d in dataset.demos]
    assert to_mean < 0.5 * min(to_each)  # measured 0.024 vs >= 0.065 m


def test_generalises_to_new_frame_poses_fig6(dataset, model):
    demonstrator = DustSweepDemonstrator(seed=123)  # not the training seed
    for _ in range(4):
        poses = demonstrator.sample_poses()
        truth = demonstrator.demonstrate(poses, ())
        t = truth.data[:, 0]
        rep = model.reproduce(t, task_parameters(poses, t, reference_yaws=dataset.reference_yaws()))
        rmse = np.sqrt(((rep.mean[:, :3] - truth.data[:, 1:4]) ** 2).sum(1).mean())
        assert rmse < 0.1  # measured 0.049 .. 0.075 m
        for name in ("dust_1", "dust_2", "dust_pan"):
            closest = np.linalg.norm(rep.mean[:, :2] - np.array(poses[name][:2]), axis=1).min()
            assert closest < 0.05  # measured <= 0.026 m: the broom reaches every target


def test_new_poses_with_a_missing_frame_fig7(dataset, model):
    demonstrator = DustSweepDemonstrator(seed=321)
    poses = demonstrator.sample_poses()
    t = np.linspace(0, 10, 200)
    hidden = {"dust_2": False}
    task = task_parameters(poses, t, available=hidden, reference_yaws=dataset.reference_yaws())
    rep = model.reproduce(t, task)
    np.testing.assert_array_equal(rep.importance[:, DUST_2], 0.0)
    for name in ("dust_1", "dust_pan"):
        closest = np.linalg.norm(rep.mean[:, :2] - np.array(poses[name][:2]), axis=1).min()
        assert closest < 0.05
