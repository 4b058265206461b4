"""Candidate frames (issue 24 item 7, the paper's "excessive task parameters"): each frame's peak
importance over the training demonstrations (``model.frame_relevance_``), the frames that never
matter, and reproductions that carry frames the model was not trained on.

Expected values: the generator's ground truth (frame 2 of ``two_frame_demos(n_frames=3)`` is a
random frame the movement does not depend on), the loop reference's eq 8 on every training
demonstration, and the reproduction without the unknown frame.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _problems import random_demos
from _relevance import loop_relevance
from _two_frames import two_frame_demos

from workbench.cli import main
from workbench.io import load_model, save_dataset
from workbench.model import TPGMM, TaskParameters, UnknownFrameWarning, known_frames
from workbench.model.candidates import never_matter
from workbench.server.panels.model import fit_info
from workbench.session import Session
from workbench.tasks.demoset import DemoSet
from workbench.tasks.planar import with_task

NAMES = ("start", "end", "stray")


def _fit(demos, k: int = 5) -> TPGMM:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TPGMM(n_components=k).fit(demos)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_an_irrelevant_frame_has_a_low_peak_importance_and_is_listed(seed):
    relevance = _fit(two_frame_demos(seed, n_frames=3)).frame_relevance_
    assert relevance.shape == (3,)
    assert relevance[:2].min() > 0.9  # the start and end frames lead their phases
    assert relevance[2] < min(1.0 / 3.0, 0.5 * relevance[:2].min())
    assert never_matter(relevance, NAMES) == ["stray"]


def test_frame_relevance_is_the_loop_references_peak_importance_over_the_demos():
    demos = random_demos(3, n_demos=2, n_steps=14, n_frames=3, d=3)
    model = _fit(demos, k=3)
    np.testing.assert_allclose(model.frame_relevance_, loop_relevance(model, demos), atol=1e-9)


def _extra_frame_task(task: TaskParameters, at: int) -> tuple[TaskParameters, list[str]]:
    """``task`` with an unknown frame ``"cup"`` inserted at position ``at``."""
    rng = np.random.default_rng(4)
    A_extra = np.eye(3) + np.diag([0.0, 0.5, -0.3])
    b_extra = np.array([0.0, *rng.normal(size=2)])
    A = np.insert(task.A, at, np.broadcast_to(A_extra, task.A[:, 0].shape), axis=1)
    b = np.insert(task.b, at, np.broadcast_to(b_extra, task.b[:, 0].shape), axis=1)
    available = np.insert(task.available, at, True, axis=1)
    names = ["start", "end"]
    names.insert(at, "cup")
    return TaskParameters(A, b, available), names


@pytest.mark.parametrize("at", [0, 1, 2])
def test_a_reproduction_with_an_unknown_frame_equals_the_one_without_it(at):
    model = _fit(two_frame_demos(5))
    held = two_frame_demos(105, n_demos=1)[0]
    t = held.data[:, 0]
    extra, names = _extra_frame_task(held.task, at)
    with pytest.warns(UnknownFrameWarning, match="'cup'") as caught:
        kept, ignored = known_frames(extra, names, ["start", "end"])
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    assert ignored == ("cup",)
    with_extra, without = model.reproduce(t, kept), model.reproduce(t, held.task)
    for name in ("mean", "covariance", "importance", "log_precision"):
        assert np.array_equal(getattr(with_extra, name), getattr(without, name)), name


def test_known_frames_reorders_and_refuses_a_missing_model_frame():
    held = two_frame_demos(7, n_demos=1)[0].task
    swapped = TaskParameters(held.A[:, ::-1], held.b[:, ::-1], held.available[:, ::-1])
    kept, ignored = known_frames(swapped, ["end", "start"], ["start", "end"])
    assert ignored == () and np.array_equal(kept.A, held.A) and np.array_equal(kept.b, held.b)
    with pytest.raises(ValueError, match=r"\['end'\] are not in"):
        known_frames(held, ["start", "cup"], ["start", "end"])


@pytest.fixture(scope="module")
def stray_path(tmp_path_factory):
    demoset = with_task(DemoSet(two_frame_demos(seed=1, n_frames=3), NAMES, ("x1", "x2"), ("", "")))
    return save_dataset(tmp_path_factory.mktemp("candidates") / "stray.npz", demoset)


@pytest.fixture(scope="module")
def session(stray_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Session(dataset=stray_path, n_components=5)


def test_cli_fit_prints_the_frame_relevance(stray_path, tmp_path, capsys):
    out = tmp_path / "model.npz"
    assert main(["fit", str(stray_path), "-k", "5", "--out", str(out)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("frame relevance"))
    assert line.endswith("; never matter: stray")
    peaks = dict(part.rsplit(" ", 1) for part in line.split(": ", 1)[1].split(";")[0].split(", "))
    assert float(peaks["start"]) > 0.9 and float(peaks["stray"]) < 1.0 / 3.0
    model, _ = load_model(out)  # the relevance is saved with the model
    np.testing.assert_allclose(model.frame_relevance_, [float(peaks[n]) for n in NAMES], atol=0.005)


def test_the_session_lists_the_frames_that_never_matter(session):
    assert session.frames_that_never_matter() == ["stray"]
    assert fit_info(session).splitlines()[-1] == "Frames that never matter: stray"


def test_a_session_reproduction_ignores_an_unknown_frame_with_a_notice(session):
    end = session.poses["end"]
    moved = (end[0] + 0.05, end[1], end[2])
    plain = session.reproduce_at({"end": moved})
    assert session.notice == ""
    with pytest.warns(UnknownFrameWarning, match="'cup'"):
        extra = session.reproduce_at({"end": moved, "cup": (0.1, 0.2, 0.0)}, observed={"cup": True})
    assert session.notice == "ignored frame(s) 'cup': the model was not trained on them"
    assert np.array_equal(extra.mean, plain.mean) and np.array_equal(extra.covariance, plain.covariance)
    assert session.poses["end"] == end  # the Session's own frames did not move
    assert not np.array_equal(plain.mean, session.reproduction.mean)
