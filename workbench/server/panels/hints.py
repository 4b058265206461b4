"""Tooltips of the model settings and the gate, in plain words with the paper's equation numbers
(Alizadeh, Calinon, Caldwell, ICRA 2014). The first words and the allowed range of each model
setting come from its spec (:mod:`workbench.model.settings`)."""

from workbench.model.settings import SETTINGS
from workbench.session.limits import Limit

K = (
    f"K: the {SETTINGS['n_components'].help} ({Limit.of_setting('n_components').allowed}). More fits "
    "the demonstrations closer but needs more data; Compute BIC suggests a K. Refit applies it."
)
REG = (
    f"reg: {SETTINGS['reg'].help} ({Limit.of_setting('reg').allowed}; reg times the identity, in "
    "squared output units) so that none collapses onto a few points. Larger: smoother, less "
    "precise. Refit applies it."
)
E_STEP = (
    "E-step: how EM weighs each point for each component. 'paper': from the product of the "
    "frames' Gaussians (eqs 1-3); 'frames': from each frame's Gaussian separately, the exact EM "
    "of the likelihood the M-step (eq 4) maximises. Changing it needs Refit."
)
FUSION = (
    "fusion: how the frames are combined in a reproduction. 'components': multiply the observed "
    "frames' Gaussians per component, then regress (eqs 1-2, 5-7; the paper). 'frames': regress "
    "in each frame, then multiply the per-frame results (pbdlib). Applies at once, no refit."
)
COVARIANCE = (
    "covariance: the spread of the reproduction. 'paper': sum of phi_i^2 times each component's "
    "conditional covariance (eq 7). 'moment': the mixture's full moment (adds the spread of the "
    "components' means). Applies at once, no refit."
)
REFIT = "Fit the model again with K, reg and the E-step shown (runs in the background)."
BIC = (
    "BIC: fits a model for each K of the range and scores fit against size (lower is better); "
    "the K at the lowest BIC is a good choice."
)
GATE = (
    "The gate: at each step the reproduction's precision |Sigma_hat^-1| (inverse of eq 7's "
    "covariance, Fig. 8) says how sure the model is. Where log10 of it falls below this "
    "threshold the robot should wait (e.g. for a hidden frame to come back). Press Enter."
)
NOVELTY_GATE = (
    "Precision cannot see a frame placed or turned as in no demonstration: the model then "
    "extrapolates confidently. Tick to also close the gate wherever such a frame is observed."
)
REFERENCE = (
    "The path the model reproduces with every frame observed at every step (same poses), drawn "
    "faint when a frame is hidden or windowed, to compare with."
)
