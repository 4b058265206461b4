"""Candidate frames (the paper's "excessive task parameters"): which frames matter, and frames a
model was not trained on.

``frame_relevance`` is each frame's peak importance (eqs 8-10) over the training
demonstrations, each reproduced with its own task parameters and availability: a frame whose peak
stays low never matters to the movement. ``known_frames`` keeps, of task parameters given with
frame names, the frames the model knows, in the model's order, and ignores the others with an
``UnknownFrameWarning`` naming them.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.model.data import Demonstration, TaskParameters
from workbench.model.exceptions import UnknownFrameWarning


def frame_relevance(model: Any, demos: Sequence[Demonstration] | Demonstration) -> np.ndarray:
    """Each frame's peak importance ``max_{m, n} F_{n,j}`` (eq 8) over the demonstrations
    ``demos``, each reproduced on its own times, task parameters and availability: ``(P,)`` in
    ``[0, 1]`` (0 for a frame never observed).

    A reproduction is step by step (each step's GMR, product and importance depend on that step's
    input and frames only), so the demonstrations are reproduced together, as one task of all
    their steps: the same numbers as one reproduction per demonstration, in one pass."""
    demos = [demos] if isinstance(demos, Demonstration) else list(demos)
    with warnings.catch_warnings():  # the training inputs lie in the training range
        warnings.simplefilter("ignore")
        rep = model.reproduce(np.concatenate([demo.data[:, 0] for demo in demos]), _joined(demos))
    return np.maximum(rep.importance.max(axis=0), 0.0)


def _joined(demos: list[Demonstration]) -> TaskParameters:
    """The task parameters of all the demonstrations' steps, one after the other (validated
    already: each demonstration's are)."""
    if len(demos) == 1:
        return demos[0].task
    poses = [demo.pose_covariance for demo in demos]
    pose = None
    if any(p is not None for p in poses):
        pose = np.concatenate([
            np.zeros(demo.A.shape) if p is None else p for demo, p in zip(demos, poses, strict=True)
        ])
    return TaskParameters._validated(
        *(np.concatenate([getattr(demo, key) for demo in demos]) for key in ("A", "b", "available")),
        pose,
    )


def never_matter(relevance: np.ndarray, names: Sequence[str]) -> list[str]:
    """The names of the frames whose peak importance ``relevance (P,)`` stays below an equal
    share ``1 / P``: at no step of any training demonstration does the frame have the say of an
    equal share, so it never matters (a relevant frame leads somewhere, with a peak near 1)."""
    below = 1.0 / len(relevance)
    return [name for name, peak in zip(names, relevance, strict=True) if peak < below]


def known_frames(
    task: TaskParameters, names: Sequence[str], model_names: Sequence[str]
) -> tuple[TaskParameters, tuple[str, ...]]:
    """The task parameters of the frames ``model_names`` (in that order) out of ``task``, whose
    frames are named ``names``; frames the model does not know are ignored with one
    ``UnknownFrameWarning`` naming them. Returns the task and the ignored names.

    Raises ``ValueError`` when a frame of the model is missing from ``names`` or a name repeats.
    """
    names, model_names = [str(n) for n in names], [str(n) for n in model_names]
    if len(names) != task.n_frames:
        raise ValueError(f"{len(names)} frame names for task parameters with {task.n_frames} frames")
    if len(set(names)) != len(names):
        raise ValueError(f"frame names repeat: {names}; give each frame its own name")
    missing = [n for n in model_names if n not in names]
    if missing:
        raise ValueError(f"the model's frame(s) {missing} are not in the task's frames {names}; give them")
    ignored = tuple(n for n in names if n not in model_names)
    if not ignored:
        if names == model_names:
            return task, ()
    else:
        warnings.warn(notice(ignored), UnknownFrameWarning, stacklevel=2)
    order = [names.index(n) for n in model_names]
    pose = None if task.pose_covariance is None else task.pose_covariance[:, order]
    kept = TaskParameters(task.A[:, order], task.b[:, order], task.available[:, order], pose_covariance=pose)
    return kept, ignored


def notice(ignored: Sequence[str]) -> str:
    """The one-line notice for frames the model was not trained on."""
    listed = ", ".join(repr(n) for n in ignored)
    return f"ignored frame(s) {listed}: the model was not trained on them"
