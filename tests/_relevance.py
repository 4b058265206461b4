"""Eq 8's peak importance over the training demonstrations, by the loop-by-loop reference (what
``TPGMM.frame_relevance_`` is compared with)."""

from __future__ import annotations

import numpy as np

from workbench.model import TPGMM, reference


def loop_relevance(model: TPGMM, demos) -> np.ndarray:
    """``(P,)``: each frame's largest importance over every step of ``demos``."""
    share = np.maximum(model.evidence_share_.T, 1e-10)
    peak = np.zeros(model.n_frames_)
    for demo in demos:
        importance = reference.reproduce(
            demo.data[:, 0], demo.A, demo.b, demo.available, model.priors_, model.means_,
            model.covariances_, share=share,
        )[3]
        peak = np.maximum(peak, importance.max(0))
    return peak
