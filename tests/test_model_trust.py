"""No evidence, no say (issue 13, item 1-2): a frame that a component saw at (almost) no points
carries (almost) no information there. Two-frame planar problems from ``_two_frames``."""

from __future__ import annotations

import numpy as np
import pytest
from _two_frames import END, START, start_frame_seen_until, true_movement, two_frame_demos, with_availability

from workbench.model import TPGMM, Demonstration, TaskParameters
from workbench.model.evidence import EVIDENCE_FLOOR, weighted_frame_statistics
from workbench.model.tpgmm import TrainingSet, frame_marginals


def _held_out(seed: int, n_frames: int = 2) -> tuple[Demonstration, np.ndarray]:
    """A new demonstration of the same task and its noise-free movement ``(T, 2)``."""
    demo = two_frame_demos(seed + 100, n_demos=1, n_frames=n_frames)[0]
    return demo, true_movement(demo.data[:, 0], demo.A[0], demo.b[0])


def _hidden_after(demo: Demonstration, frame: int, t_seen: float) -> TaskParameters:
    available = demo.available.copy()
    available[demo.data[:, 0] >= t_seen, frame] = False
    return TaskParameters(demo.A, demo.b, available)


@pytest.mark.parametrize("n_components", [4, 5])
@pytest.mark.parametrize("seed", [0, 1])
def test_frame_seen_only_before_0_2_has_no_say_at_the_end_issue_end_miss_0_34_to_0_90(seed, n_components):
    """Issue 13, case 1: the start frame is observed only while t < 0.2 in training and visible
    throughout at reproduction. Before: end point missed by 0.34-0.90 (0.06-0.08 with the frame
    hidden after 0.2), the frame's importance at the end 0.26-1.00."""
    model = TPGMM(n_components=n_components).fit(start_frame_seen_until(two_frame_demos(seed), 0.2))
    demo, truth = _held_out(seed)
    visible = model.reproduce(demo.data[:, 0], demo.task)
    hidden = model.reproduce(demo.data[:, 0], _hidden_after(demo, START, 0.2))
    end_visible = np.linalg.norm(visible.mean[-1] - truth[-1])
    end_hidden = np.linalg.norm(hidden.mean[-1] - truth[-1])
    assert visible.importance[-1, START] <= 0.1, (
        f"end importance {visible.importance[-1, START]:.2f} (was 0.26-1.00)"
    )
    assert end_visible <= end_hidden + 0.005, (
        f"end miss {end_visible:.3f} vs {end_hidden:.3f} hidden (was 0.34-0.90)"
    )
    assert end_hidden < 0.05
    # the end of the movement (fixed in the end frame) is as good as with the frame hidden
    late = demo.data[:, 0] >= 0.7
    rmse_visible, rmse_hidden = (
        np.sqrt(((r.mean[late] - truth[late]) ** 2).sum(1).mean()) for r in (visible, hidden)
    )
    assert rmse_visible <= rmse_hidden + 0.002, (
        f"after 0.7: rmse {rmse_visible:.4f} vs {rmse_hidden:.4f} hidden"
    )
    # and the start frame still leads at the start, where it was seen
    assert visible.importance[demo.data[:, 0] < 0.1, START].min() > 0.9


def test_briefly_seen_frame_is_broad_where_unseen_issue_traces_0_0015_to_0_013():
    """Before, the start frame's local covariances of the components active after 0.2 had traces
    0.0015-0.013, narrower than the 0.017-0.58 of a model that saw the frame throughout."""
    demos = two_frame_demos(0)
    brief = TPGMM(n_components=5).fit(start_frame_seen_until(demos, 0.2))
    full = TPGMM(n_components=5).fit(demos)
    late = brief.means_[END, :, 0] > 0.3  # components active after 0.3
    traces = np.trace(brief.covariances_[START], axis1=-2, axis2=-1)
    assert traces[late].min() > 100 * np.trace(full.covariances_[START], axis1=-2, axis2=-1).max()
    assert np.all(brief.frame_evidence_[late, START] < 1.0)


def _seen_at_one_step(demos: list[Demonstration]) -> list[Demonstration]:
    """Frame 2 (irrelevant) observed at step 50 of the first demonstration only."""
    masks = []
    for m, demo in enumerate(demos):
        available = demo.available.copy()
        available[:, 2] = False
        if m == 0:
            available[50, 2] = True
        masks.append(available)
    return with_availability(demos, masks)


@pytest.mark.parametrize("seed", [0, 1])
def test_frame_seen_at_one_step_of_one_demo_has_no_say_issue_importance_0_99_moved_1_47(seed):
    """Issue 13: a frame seen at one step of one demonstration got importance 0.99 everywhere
    (all its covariances reg * I) and moved the reproduction by 1.47."""
    demos = two_frame_demos(seed, n_frames=3)
    model = TPGMM(n_components=5).fit(_seen_at_one_step(demos))
    np.testing.assert_allclose(model.frame_evidence_[:, 2].sum(), 1.0)  # one point, shared out
    demo, _ = _held_out(seed, n_frames=3)
    t = demo.data[:, 0]
    seen = model.reproduce(t, demo.task)
    without = np.ones((len(t), 3), bool)
    without[:, 2] = False
    unseen = model.reproduce(t, TaskParameters(demo.A, demo.b, without))
    two = TPGMM(n_components=5).fit([Demonstration(m.data, m.A[:, :2], m.b[:, :2]) for m in demos])
    two_frames = two.reproduce(t, TaskParameters(demo.A[:, :2], demo.b[:, :2]))
    assert seen.importance[:, 2].max() < 0.01, f"importance {seen.importance[:, 2].max():.3f} (was 0.99)"
    moved = np.abs(seen.mean - unseen.mean).max()
    assert moved < 0.02, f"the frame moves the reproduction by {moved:.3f} (was 1.47)"
    # training barely affected (1e-4 held for fits stopped on a drop before they settled; the
    # settled fits of seed 0 differ by 2.1e-4)
    np.testing.assert_allclose(unseen.mean, two_frames.mean, atol=3e-4)


# -- the widening against statistics computed by hand (issue 15, item 1) ---------------------------


def _hand_problem():
    """One demonstration of 40 steps, two frames; frame 1 observed at steps 5..24 only, with a
    rotated, scaled and shifted A (its local points differ from the hidden steps' data)."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 40)
    data = np.column_stack([t, np.sin(3 * t) + 2.0, np.cos(2 * t) - 1.0]) + 0.05 * rng.normal(
        size=(40, 3)
    ) * [0, 1, 1]
    A1 = np.eye(3)
    A1[1:, 1:] = [[0.0, -2.0], [2.0, 0.0]]
    A = np.stack([np.eye(3), A1])
    b = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, -1.5]])
    available = np.ones((40, 2), bool)
    available[:5, 1] = available[25:, 1] = False
    return Demonstration(data, A, b, available)


def _hand_statistics(demo: Demonstration, weights: np.ndarray, reg: float, min_evidence: float):
    """Eq 4 and the widening, by hand for frame 1 from its observed local points only.

    ``weights (N,)``: responsibilities of one component. Returns mean ``(d,)``, covariance ``(d, d)``.
    """
    observed = demo.available[:, 1]
    A1, b1 = demo.A[0, 1], demo.b[0, 1]
    local = np.linalg.solve(A1, (demo.data[observed] - b1).T).T  # observed steps only
    w = weights[observed]
    n = w.sum()
    mean = (w @ local) / n if n > 0 else local.mean(0)
    diff = local - mean
    scatter = (diff * w[:, None]).T @ diff / n if n > 0 else np.zeros((3, 3))
    marginal = np.cov(local.T, ddof=0)
    inverse = np.linalg.inv(A1)
    seen_data = inverse @ np.cov(demo.data.T, ddof=0) @ inverse.T
    scale = marginal + seen_data
    widen = max(min_evidence / max(n, min_evidence * 1e-10) - 1.0, 0.0)
    return mean, scatter + widen * scale + reg * np.eye(3)


@pytest.mark.parametrize("evidence", [0.0, 1.0, 4.5, 8.999, 9.0, 15.0])
def test_widening_matches_hand_statistics_of_the_observed_local_points(evidence):
    """The low-evidence form against a hand computation from the observed local points only
    (mean, eq 4 scatter, and Psi = their covariance + the data's covariance seen through the frame)."""
    demo = _hand_problem()
    training = TrainingSet.from_demos([demo])
    prior = frame_marginals(training, 1e-4)
    rng = np.random.default_rng(0)
    raw = rng.uniform(0.2, 1.0, size=40)
    raw[~demo.available[:, 1]] = rng.uniform(0.2, 1.0, size=20)  # hidden steps' weight must not count
    observed_total = raw[demo.available[:, 1]].sum()
    gamma = raw * (evidence / observed_total if evidence else 0.0)
    gamma[~demo.available[:, 1]] = raw[~demo.available[:, 1]]
    weights = (gamma[:, None] * demo.available)[:, :, None]
    means, covs, got_evidence, _, _ = weighted_frame_statistics(weights, training, prior.scale, 1e-4, 9.0)
    mean, cov = _hand_statistics(demo, gamma, 1e-4, 9.0)
    assert got_evidence[1, 0] == pytest.approx(evidence, abs=1e-12)
    np.testing.assert_allclose(means[1, 0], mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(covs[1, 0], cov, rtol=1e-9, atol=1e-12)


def test_precision_falls_to_zero_linearly_with_the_evidence():
    demo = _hand_problem()
    training = TrainingSet.from_demos([demo])
    prior = frame_marginals(training, 0.0)
    shape = demo.available[:, 1].astype(float)[:, None] * demo.available
    log_precision = []
    for n in (1e-3, 1e-2, 1e-1):
        weights = (shape * n / shape[:, 1].sum())[:, :, None]
        _, covs, _, _, _ = weighted_frame_statistics(weights, training, prior.scale, 0.0, 9.0)
        log_precision.append(-np.linalg.slogdet(covs[1, 0])[1])
    # each 10x more evidence, 10x more precision in each of the d = 3 coordinates
    np.testing.assert_allclose(np.diff(log_precision), 3 * np.log(10), rtol=1e-2)
    weights = np.zeros((40, 2, 1))
    _, covs, _, _, _ = weighted_frame_statistics(weights, training, prior.scale, 0.0, 9.0)
    np.testing.assert_allclose(covs[1, 0], (1 / EVIDENCE_FLOOR - 1) * prior.scale[1], rtol=1e-12)


def test_frame_evidence_is_the_weight_of_observed_points_per_component_and_frame():
    """``frame_evidence_ (K, P)``: each frame's column sums to its number of observed points."""
    demos = start_frame_seen_until(two_frame_demos(2), 0.2)
    model = TPGMM(n_components=4).fit(demos)
    assert model.frame_evidence_.shape == (4, 2)
    observed = sum(m.available.sum(0) for m in demos)  # 6 demos x 20 steps for the start frame
    np.testing.assert_allclose(model.frame_evidence_.sum(0), observed, rtol=1e-10)
    assert observed[START] == 120
    assert model.min_evidence_ == 3 + 6  # d + d (d + 1) / 2 for d = 3
    np.testing.assert_array_equal(model.evidence_share_, np.minimum(model.frame_evidence_ / 9.0, 1.0))
