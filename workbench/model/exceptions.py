"""Warnings of the numerical core, as classes so that users can filter them
(``warnings.simplefilter("ignore", ConvergenceWarning)``)."""

from __future__ import annotations


class ConvergenceWarning(UserWarning):
    """EM stopped before its log-likelihood settled (``workbench.model.convergence``): at
    ``max_iter``, or by pbdlib's rule on a change that was not yet small for long enough."""


class ExtrapolationWarning(UserWarning):
    """A reproduction was asked for inputs (e.g. times) outside the range of the training data."""


class DeadComponentWarning(UserWarning):
    """Some components ended EM with (almost) no responsibility; they carry no information."""


class UnknownFrameWarning(UserWarning):
    """A reproduction named frames the model was not trained on (candidate frames, the paper's
    "excessive task parameters"); they were ignored."""
