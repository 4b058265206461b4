"""Evidence counted in distinct demonstrations (issue 24, item 2): a frame seen in a single
demonstration has no say, however many points it saw there."""

from __future__ import annotations

import numpy as np
import pytest
from _problems import demo_index, stacked
from _two_frames import true_movement, two_frame_demos, with_availability

from workbench.model import TPGMM, Demonstration, TaskParameters, reference
from workbench.model.evidence import EVIDENCE_FLOOR, demo_widening, effective_demonstrations
from workbench.model.tpgmm import TrainingSet, frame_marginals


def test_effective_demonstrations_by_hand():
    # equal weights: the count; one demonstration: 1; weights 2 and 1: 3^2 / 5 = 1.8; none: 0
    per_demo = np.array([[1.0, 5.0, 2.0, 0.0], [1.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(effective_demonstrations(per_demo), [3.0, 1.0, 1.8, 0.0])


def test_demo_widening_by_hand():
    """Component 0 is seen by 4 demonstrations equally (t = min(3, 4) = 3); frame 0 sees all 4
    (share 1), frame 1 two of them (m = 2: share (2 - 1) / (3 - 1) = 1/2, widening 1), frame 2
    one (share 0, floored: widening 1e10 - 1). Component 1 lives in one demonstration (t = 1): no
    widening, whatever the frame."""
    all_ = np.array([[2.0, 3.0], [2.0, 0.0], [2.0, 0.0], [2.0, 0.0]])  # (M, K)
    frame = np.zeros((4, 3, 2))
    frame[:, 0] = all_
    frame[:2, 1, 0] = 2.0
    frame[0, 1, 1] = 3.0
    frame[3, 2, 0] = 2.0
    frame[0, 2, 1] = 1.0
    widen, demos, share = demo_widening(frame, all_, 3.0)
    np.testing.assert_allclose(demos, [[4.0, 1.0], [2.0, 1.0], [1.0, 1.0]])
    np.testing.assert_allclose(share, [[1.0, 1.0], [0.5, 1.0], [EVIDENCE_FLOOR, 1.0]])
    np.testing.assert_allclose(widen, [[0.0, 0.0], [1.0, 0.0], [1 / EVIDENCE_FLOOR - 1, 0.0]])


def _seen_in_one_demo(demos: list[Demonstration]) -> list[Demonstration]:
    """Frame 2 (irrelevant, at a random pose) observed throughout demonstration 0 only."""
    masks = [np.column_stack([m.available[:, :2], np.full(m.n_steps, k == 0)]) for k, m in enumerate(demos)]
    return with_availability(demos, masks)


def test_widening_in_demonstrations_against_the_loop_reference():
    demos = _seen_in_one_demo(two_frame_demos(1, n_demos=3, n_steps=20, n_frames=3))
    data, A, b, available = stacked(demos)
    training = TrainingSet.from_demos(demos)
    gamma = np.random.default_rng(0).dirichlet(np.ones(2), size=len(data))
    model = TPGMM(n_components=2, reg=1e-3)
    priors, means, covs, stats = model._m_step(training, gamma, frame_marginals(training, 1e-3))
    # 20 points saw frame 2, all in demonstration 0: no share, however many points
    assert np.all(stats.demo_share[2] == EVIDENCE_FLOOR) and stats.evidence[2].sum() == pytest.approx(20.0)
    want = reference.m_step(data, A, b, available, gamma, 1e-3, (demo_index(demos), 9.0, 3.0))
    for got, expected in zip((priors, means, covs), want, strict=True):
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_frame_seen_in_one_of_six_demos_has_no_say_issue_importance_0_98_rmse_0_22_to_1_54(seed):
    demos = two_frame_demos(seed, n_frames=3)
    model = TPGMM(n_components=5).fit(_seen_in_one_demo(demos))
    assert np.all(model.demo_evidence_[:, 2] == pytest.approx(1.0))  # effective: one demonstration
    without = TPGMM(n_components=5).fit([Demonstration(m.data, m.A[:, :2], m.b[:, :2]) for m in demos])
    for held in two_frame_demos(seed + 100, n_demos=3, n_frames=3):
        t = held.data[:, 0]
        truth = true_movement(t, held.A[0], held.b[0])
        rep = model.reproduce(t, held.task)
        base = without.reproduce(t, TaskParameters(held.A[:, :2], held.b[:, :2]))
        assert rep.importance[:, 2].max() <= 0.1
        rmse, base_rmse = (np.sqrt(((r.mean - truth) ** 2).sum(1).mean()) for r in (rep, base))
        assert rmse <= 1.2 * base_rmse, f"held-out RMSE {rmse:.3f} against {base_rmse:.3f} without the frame"


def test_with_every_frame_in_every_demo_nothing_changes():
    """Bit for bit the fit without the rule (min_demonstrations=1 turns it off)."""
    demos = two_frame_demos(4, n_frames=3)
    on, off = (TPGMM(n_components=4, min_demonstrations=m).fit(demos) for m in (3.0, 1.0))
    for name in ("priors_", "means_", "covariances_", "evidence_share_", "log_likelihood_history_"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name))
    assert on.n_iter_ == off.n_iter_
    with pytest.raises(ValueError, match=r"^min_demonstrations must be >= 1; 0\.5 is out of range$"):
        TPGMM(min_demonstrations=0.5).fit(demos)
