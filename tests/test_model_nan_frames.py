"""NaN and inf, a tracker's placeholder for a lost frame, are accepted in ``A`` and ``b`` where
the frame is unobserved and refused where it is observed; no NaN reaches any output (issue 24,
item 6). The expected values are the same computations with finite placeholders: the hidden
values are never used, so the results must be bit-identical."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from _problems import random_demos

from workbench import io
from workbench.model import TPGMM, Demonstration, TaskParameters
from workbench.model import chunks as chunks_module


def _placeholders(demo: Demonstration, value: float, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """``demo``'s A and b with ``value`` (or random junk if None) at every unobserved frame."""
    A, b = np.array(demo.A), np.array(demo.b)
    hidden = ~demo.available
    if value is None:
        A[hidden] = rng.normal(size=A[hidden].shape) * 1e3
        b[hidden] = rng.normal(size=b[hidden].shape) * 1e3
    else:
        A[hidden], b[hidden] = value, value
    return A, b


def _with(demos, value, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for demo in demos:
        A, b = _placeholders(demo, value, rng)
        out.append(Demonstration(demo.data, A, b, demo.available))
    return out


def test_nan_and_inf_are_accepted_where_unobserved_and_refused_where_observed():
    (demo,) = random_demos(4, n_demos=1, n_steps=20, n_frames=3)
    n, j = np.argwhere(~demo.available)[0]
    for bad in (np.nan, np.inf, -np.inf):
        A, b = np.array(demo.A), np.array(demo.b)
        A[n, j, 1, 2], b[n, j, 1] = bad, bad
        for made in (Demonstration(demo.data, A, b, demo.available), TaskParameters(A, b, demo.available)):
            assert np.all(np.isfinite(made.A)) and np.all(np.isfinite(made.b))
            np.testing.assert_array_equal(made.A[n, j], np.eye(3))  # read as the identity and 0
            np.testing.assert_array_equal(made.b[n, j], 0.0)
    m, k = np.argwhere(demo.available)[0]
    A = np.array(demo.A)
    A[m, k, 0, 0] = np.nan
    message = f"A has a non-finite value at step {m}, frame {k}, where the frame is observed"
    with pytest.raises(ValueError, match=message):
        Demonstration(demo.data, A, demo.b, demo.available)
    b = np.array(demo.b)
    b[m, k, 2] = np.inf
    with pytest.raises(ValueError, match=f"b has a non-finite value at step {m}, frame {k}"):
        TaskParameters(demo.A, b, demo.available)


def test_frames_given_once_may_be_nan_for_a_frame_never_observed():
    A = np.stack([np.eye(3), np.full((3, 3), np.nan)])
    b = np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, np.inf]])
    task = TaskParameters(A, b, np.array([True, False]), n_steps=5)
    np.testing.assert_array_equal(task.A[:, 1], np.broadcast_to(np.eye(3), (5, 3, 3)))
    with pytest.raises(ValueError, match="A has a non-finite value at step 0, frame 1"):
        TaskParameters(A, b, np.array([True, True]), n_steps=5)


@pytest.mark.parametrize("e_step", ["paper", "frames"])
@pytest.mark.parametrize("fusion", ["components", "frames"])
def test_fit_and_reproduction_with_nan_placeholders_equal_finite_ones(e_step, fusion):
    demos = random_demos(5, n_demos=3, n_steps=30, n_frames=3)
    assert any(not m.available.all() for m in demos)
    junk, nan = (TPGMM(n_components=3, e_step=e_step).fit(_with(demos, v)) for v in (None, np.nan))
    for name in ("priors_", "means_", "covariances_", "frame_evidence_", "log_likelihood_history_"):
        np.testing.assert_array_equal(getattr(nan, name), getattr(junk, name))
    demo = demos[0]
    task_nan = TaskParameters(*_placeholders(demo, np.inf), demo.available)
    task_junk = TaskParameters(*_placeholders(demo, None, np.random.default_rng(9)), demo.available)
    t = demo.data[:, 0]
    rep_nan = nan.reproduce(t, task_nan, fusion=fusion)
    rep_junk = junk.reproduce(t, task_junk, fusion=fusion)
    for name in ("mean", "covariance", "weights", "importance", "log_precision"):
        value = getattr(rep_nan, name)
        assert np.all(np.isfinite(value)), name
        np.testing.assert_array_equal(value, getattr(rep_junk, name))
    assert np.all(rep_nan.importance[~demo.available] == 0.0)
    assert np.all(np.isfinite(nan.sample(3, t, task_nan, random_state=0)))


def test_tracked_frames_with_nan_gaps_in_small_chunks(monkeypatch):
    """Frames that move at every step (a tracker: the rigid-frame inverses, the per-step
    products in precision form) with NaN where lost, the points split in chunks of 256."""
    rng = np.random.default_rng(2)
    demos, junk_demos = [], []
    for _ in range(3):
        T = 400
        t = np.linspace(0, 1, T)
        angle = rng.uniform(-1, 1) + 0.3 * t
        A = np.tile(np.eye(3), (T, 2, 1, 1))
        c, s = np.cos(angle), np.sin(angle)
        A[:, 1, 1:, 1:] = np.stack([[c, -s], [s, c]]).transpose(2, 0, 1)
        b = np.zeros((T, 2, 3))
        b[:, 1, 1:] = rng.uniform(-1, 1, 2) + 0.1 * t[:, None]
        xy = b[:, 1, 1:] + 0.2 * np.column_stack([t, t**2]) + 0.01 * rng.normal(size=(T, 2))
        data = np.column_stack([t, xy])
        available = np.ones((T, 2), bool)
        available[100:180, 1] = False
        lost_A, lost_b = A.copy(), b.copy()
        lost_A[~available], lost_b[~available] = np.nan, np.nan
        demos.append(Demonstration(data, lost_A, lost_b, available))
        junk_demos.append(Demonstration(data, A, b, available))
    monkeypatch.setattr(chunks_module, "CHUNK_BYTES", 1)
    monkeypatch.setattr(chunks_module, "STATISTICS_CHUNK_BYTES", 1)
    nan_model = TPGMM(n_components=4).fit(demos)
    junk_model = TPGMM(n_components=4).fit(junk_demos)
    np.testing.assert_array_equal(nan_model.covariances_, junk_model.covariances_)
    rep = nan_model.reproduce(demos[0].data[:, 0], demos[0].task)
    junk_rep = junk_model.reproduce(demos[0].data[:, 0], junk_demos[0].task)
    np.testing.assert_array_equal(rep.mean, junk_rep.mean)
    assert np.all(np.isfinite(rep.log_precision)) and np.all(rep.importance[100:180, 1] == 0)


def test_a_dataset_file_with_nan_placeholders_gives_the_same_session(tmp_path):
    """The bundled dust set with NaN in A and b wherever a frame is unobserved (as the bag
    import writes them): the Session's model, reproduction and plots equal the bundled set's."""
    from workbench.session import Session

    source = io.bundled_dataset_path()
    with np.load(source) as npz:
        arrays = {k: npz[k] for k in npz.files}
    hidden = ~arrays["available"]
    assert hidden.any()
    arrays["A"][hidden], arrays["b"][hidden] = np.nan, np.nan
    path = tmp_path / "lost.npz"
    np.savez(path, **arrays)
    shutil.copy(source.with_suffix(".json"), path.with_suffix(".json"))
    json.loads(path.with_suffix(".json").read_text())  # the sidecar belongs to the arrays
    lost, bundled = Session(dataset=str(path)), Session(dataset=str(source))
    np.testing.assert_array_equal(lost.model.covariances_, bundled.model.covariances_)
    for name in ("mean", "covariance", "importance", "log_precision"):
        value = getattr(lost.reproduction, name)
        assert np.all(np.isfinite(value))
        np.testing.assert_array_equal(value, getattr(bundled.reproduction, name))
