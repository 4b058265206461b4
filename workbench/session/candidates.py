"""Candidate frames at the Session level (the paper's "excessive task parameters"): a
reproduction for frame poses given by name, where names the model was not trained on are
ignored with a one-line notice, and the frames whose importance never matters."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

from workbench.model import Reproduction, UnknownFrameWarning
from workbench.model.candidates import never_matter, notice

__all__ = ["CandidatesMixin"]


class CandidatesMixin:
    """``reproduce_at`` and ``frames_that_never_matter`` for :class:`workbench.session.Session`
    ."""

    notice: str = ""
    """The last notice of ``reproduce_at`` (e.g. the frames it ignored), ``""`` if none."""

    def reproduce_at(
        self, poses: Mapping[str, Sequence[float]], observed: Mapping[str, bool] | None = None
    ) -> Reproduction:
        """The reproduction with the named frames at ``poses`` (and, by name, ``observed``);
        the frames not named keep their current pose and flag. Names that are not frames of
        the model are ignored: :attr:`notice` names them (one line) and an
        ``UnknownFrameWarning`` is raised as a warning, never an error. The Session's own state
        does not change."""
        observed = dict(observed or {})
        with self.lock:
            names = self.frame_names
            ignored = [n for n in dict.fromkeys([*poses, *observed]) if n not in names]
            merged = self.poses
            merged.update({n: self.task.canonical_pose(p) for n, p in poses.items() if n in names})
            flags = self.observed
            flags.update({n: bool(v) for n, v in observed.items() if n in names})
            windows = self.state.windows
            self.check_some_frame_observed(flags, windows, "a frame")
            task = self.task_parameters(self.grid, self.availability_of(flags, windows), poses=merged)
            model, settings, t = self.state.model, dict(self.state.settings), self.grid
            self.notice = notice(ignored) if ignored else ""
        if ignored:
            warnings.warn(self.notice, UnknownFrameWarning, stacklevel=2)
        return model.reproduce(t, task, fusion=settings["fusion"], covariance=settings["covariance"])

    def frames_that_never_matter(self) -> list[str]:
        """The frames whose peak importance over the training demonstrations
        (``model.frame_relevance_``) stays below an equal share ``1 / P``: they never matter to
        the movement (the paper's excessive task parameters). Empty for a model without it."""
        with self.lock:
            relevance = getattr(self.state.model, "frame_relevance_", None)
            names = self.frame_names
        return [] if relevance is None else never_matter(relevance, names)
