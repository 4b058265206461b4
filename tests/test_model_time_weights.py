"""Time weights from the evidence (issue 24 item 3; ``workbench.model.time_weights``): with
``fusion="frames"`` a step's time weights combine the frames' own time responsibilities by the
evidence ``tau_ij = n_ij s_ij`` of each frame's Gaussian of each component, and every frame's GMR
uses them (time is not transformed, so it is one time marginal).

Expected values: a hand computation, the loop reference (``reference.reproduce_frames_detailed``
with ``time_trust``), and the fits of the issue's cases (a frame observed at one step).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _problems import check_against_reference, random_demos, random_model, stacked
from _two_frames import two_frame_demos, with_availability

from workbench.model import TPGMM, TaskParameters, reference
from workbench.model.reproduction import reproduce


def test_pooled_time_weights_and_mean_by_hand():
    """Two identity frames, two components. Frame 0: time means 0 and 1, variance 1, so at
    t = 0.5 its ``h = priors = (1/2, 1/2)``. Frame 1: time means 0.5 and 0.5 + delta with
    ``delta^2 / 2 = ln 4`` (variance 1), so ``h = (4/5, 1/5)``. Evidence ``tau = [[1, 1], [3, 1]]``:
    ``c = ((0.5 + 3 * 0.8) / 4, (0.5 + 0.2) / 2) = (0.725, 0.35)``, ``h = c / 1.075``. Outputs
    uncorrelated with time, unit variance; component means (0, 2) in frame 0 and (1, 3) in frame 1.
    Both frames use that ``h``, so both have variance ``h0^2 + h1^2`` (paper covariance, no reg)
    and the product is the average of their means ``h0 * 0.5 + h1 * 2.5 + ...``."""
    delta = np.sqrt(2.0 * np.log(4.0))
    means = np.array([[[0.0, 0.0], [1.0, 2.0]], [[0.5, 1.0], [0.5 + delta, 3.0]]])
    covs = np.broadcast_to(np.eye(2), (2, 2, 2, 2)).copy()
    trust = np.array([[1.0, 1.0], [3.0, 1.0]])
    task = TaskParameters(np.broadcast_to(np.eye(2), (2, 2, 2)), np.zeros((2, 2)), n_steps=1)
    rep = reproduce(np.array([0.5, 0.5]), means, covs, np.array([0.5]), task, "frames", time_trust=trust)
    h = np.array([0.725, 0.35]) / 1.075
    np.testing.assert_allclose(rep.weights[0], h, rtol=1e-12)
    frame_means = np.array([h @ [0.0, 2.0], h @ [1.0, 3.0]])
    np.testing.assert_allclose(rep.mean[0, 0], frame_means.mean(), rtol=1e-12)
    np.testing.assert_allclose(rep.covariance[0, 0, 0], (h @ h) / 2.0, rtol=1e-12)
    plain = reproduce(np.array([0.5, 0.5]), means, covs, np.array([0.5]), task, "frames")
    np.testing.assert_allclose(plain.weights[0], [0.65, 0.35], rtol=1e-12)  # the equal mean, before


@pytest.mark.parametrize("covariance", ["paper", "moment"])
def test_pooled_time_weights_match_the_loop_reference(covariance):
    demos = random_demos(11, n_demos=1, n_steps=15, n_frames=3, d=3)
    data, A, b, available = stacked(demos)
    priors, means, covs = random_model(11, n_comp=3)
    trust = np.random.default_rng(5).uniform(0.01, 50.0, size=(3, 3))
    t = data[:, 0]
    rep = reproduce(priors, means, covs, t, TaskParameters(A, b, available), "frames", covariance, 1e-3,
                    time_trust=trust)
    expected = reference.reproduce_frames_detailed(
        t, A, b, available, priors, means, covs, 1e-3, covariance, time_trust=trust
    )
    plain = reference.reproduce_frames_detailed(t, A, b, available, priors, means, covs, 1e-3, covariance)
    assert np.abs(expected[0] - plain[0]).max() > 1e-2  # the evidence matters here
    check_against_reference(rep, expected)


def _quiet_fit(demos, **params) -> TPGMM:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TPGMM(n_components=5, **params).fit(demos)


def test_every_frame_in_every_demo_is_unchanged_bit_for_bit():
    model = _quiet_fit(two_frame_demos(0, n_frames=3))
    demo = two_frame_demos(100, n_demos=1, n_frames=3)[0]
    t = demo.data[:, 0]
    for covariance in ("paper", "moment"):
        rep = model.reproduce(t, demo.task, fusion="frames", covariance=covariance)
        no_trust = reproduce(
            model.priors_, model.means_, model.covariances_, t, demo.task, "frames", covariance,
            model.reg_diagonal_, share=np.maximum(model.evidence_share_.T, 1e-10),
            input_range=np.stack([model.data_min_[[0]], model.data_max_[[0]]]),
        )
        for name in ("mean", "covariance", "weights", "importance", "log_precision"):
            assert np.array_equal(getattr(rep, name), getattr(no_trust, name)), name


def _one_step(demos, every_demo: bool):
    """Frame 2 observed only at step 50 of the first demonstration, or of every one."""
    masks = []
    for k, demo in enumerate(demos):
        available = demo.available.copy()
        available[:, 2] = False
        available[50, 2] = every_demo or k == 0
        masks.append(available)
    return with_availability(demos, masks)


def _seen_against_hidden(model: TPGMM, seed: int, fusion: str) -> tuple[float, float]:
    demo = two_frame_demos(seed + 100, n_demos=1, n_frames=3)[0]
    t = demo.data[:, 0]
    hidden = demo.available.copy()
    hidden[:, 2] = False
    seen = model.reproduce(t, demo.task, fusion=fusion)
    unseen = model.reproduce(t, TaskParameters(demo.A, demo.b, hidden), fusion=fusion)
    return float(np.abs(seen.mean - unseen.mean).max()), float(np.abs(seen.weights - unseen.weights).max())


@pytest.mark.parametrize("seed", [0, 1])
def test_a_frame_seen_at_one_step_of_one_demo_has_no_say_in_time(seed):
    """Issue case 3 with the demonstration count off (``min_demonstrations=1``): before, the
    equal mean gave the frame's flat time marginal a third of the say (weights moved by 0.33)."""
    model = _quiet_fit(_one_step(two_frame_demos(seed, n_frames=3), every_demo=False), min_demonstrations=1)
    assert model.evidence_share_[:, 2].max() > 0.05  # item 2's demonstration rule is not what acts
    for fusion, bound in (("frames", 0.01), ("components", 0.05)):  # components: the product's
        moved, weights_moved = _seen_against_hidden(model, seed, fusion)  # phi (eq 2), unchanged
        assert moved < 0.05, fusion
        assert weights_moved < bound, fusion


def test_a_frame_seen_at_one_step_of_every_demo_does_not_take_the_say_in_time():
    """Seen in each of 6 demonstrations (item 2 does not discount it: demonstration share 1), its
    time marginal comes from ~6 points against the others' ~100 per component."""
    model = _quiet_fit(_one_step(two_frame_demos(2, n_frames=3), every_demo=True))
    assert model.demo_evidence_[:, 2].max() >= model.min_demonstrations  # demonstration share 1
    _, weights_moved = _seen_against_hidden(model, 2, "frames")
    assert weights_moved < 0.05  # the equal mean moved them by 1/3 of the say (0.33)
