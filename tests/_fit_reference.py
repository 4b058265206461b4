"""The fit as it was before its fast paths: the slow reference of ``test_model_fit_fast_paths``.

A frozen copy of the E-step's per-frame quadratic forms, the M-step's frame-by-frame weighted
statistics (with the evidence in demonstrations computed at every iteration) and the frame
relevance reproduced demonstration by demonstration, exactly as ``TPGMM.fit`` computed them
before the fast paths for fully observed data. ``ReferenceTPGMM.fit`` runs them; the fast fit must
give the same numbers, bit for bit where every frame is observed.
"""

from __future__ import annotations

import warnings

import numpy as np

from workbench.model import TPGMM, Demonstration
from workbench.model.chunks import chunk_slices, points_per_chunk, statistics_points_per_chunk
from workbench.model.evidence import EVIDENCE_FLOOR, FrameStatistics, demo_widening
from workbench.model.gaussian import LOG_2PI, inverse_cholesky, logsumexp
from workbench.model.pose_training import deconvolve
from workbench.model.products import LocalPrecisions, log_product_densities


def _by_demo(demo: np.ndarray, n_demos: int) -> np.ndarray:
    out = np.zeros((len(demo), n_demos))
    out[np.arange(len(demo)), demo] = 1.0
    return out


def _weighted_sums(weights, training, mask):
    centred = training.centred
    n_frames, n_points, d = centred.shape
    k = weights.shape[-1]
    if mask is None:
        def frame_weights(j, part):
            return weights[part, j]
    else:
        def frame_weights(j, part):
            return weights[part] * mask[part, j, None]
    parts = list(chunk_slices(n_points, statistics_points_per_chunk(k, d)))
    tiny = np.finfo(float).tiny
    total = np.zeros((n_frames, k))
    centred_mean = np.zeros((n_frames, k, d))
    scatter = np.zeros((n_frames, k, d, d))
    n_demos = int(training.demo.max()) + 1
    per_demo = np.zeros((n_demos, n_frames, k))
    per_demo_all = np.zeros((n_demos, k))
    for part in parts:
        w_all = weights[part] if mask is not None else weights[part].max(axis=1)
        per_demo_all += _by_demo(training.demo[part], n_demos).T @ w_all
    for j in range(n_frames):
        for part in parts:
            w = frame_weights(j, part)
            total[j] += w.sum(0)
            centred_mean[j] += w.T @ centred[j, part]
            per_demo[:, j] += _by_demo(training.demo[part], n_demos).T @ w
        centred_mean[j] /= np.maximum(total[j], tiny)[:, None]
        for part in parts:
            diff = centred[j, part] - centred_mean[j, :, None, :]
            weighted = diff * frame_weights(j, part).T[:, :, None]
            scatter[j] += np.swapaxes(weighted, 1, 2) @ diff
    return total, centred_mean, scatter, per_demo, per_demo_all


def weighted_frame_statistics(weights, training, scale, reg, min_evidence, ddof=0.0, mask=None,
                              min_demos=3.0) -> FrameStatistics:
    centred = training.centred
    n_frames, _, d = centred.shape
    tiny = np.finfo(float).tiny
    total, centred_mean, scatter, per_demo, per_demo_all = _weighted_sums(weights, training, mask)
    cov = scatter / np.maximum(total - ddof, tiny)[..., None, None]
    widen = np.maximum(min_evidence / np.maximum(total, min_evidence * EVIDENCE_FLOOR) - 1.0, 0.0)
    by_demos, demos, demo_share = demo_widening(per_demo, per_demo_all, min_demos)
    widen = np.maximum(widen, by_demos)
    reg_diag = np.broadcast_to(np.asarray(reg, dtype=float), (n_frames, d))
    cov = cov + widen[..., None, None] * scale[:, None] + (reg_diag[..., :, None] * np.eye(d))[:, None]
    return FrameStatistics(centred_mean + training.centre[:, None, :], cov, total, demos, demo_share)


def frame_relevance(model, demos) -> np.ndarray:
    demos = [demos] if isinstance(demos, Demonstration) else list(demos)
    peak = np.zeros(model.n_frames_)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for demo in demos:
            rep = model.reproduce(demo.data[:, 0], demo.task)
            peak = np.maximum(peak, rep.importance.max(axis=0))
    return peak


class ReferenceTPGMM(TPGMM):
    """``TPGMM`` whose fit runs the frozen code path above (same initialisation, EM loop, checks)."""

    def fit(self, demos, progress=None):
        from workbench.model.checks import check_spread, check_time_bins
        from workbench.model.convergence import is_settled
        from workbench.model.evidence import frame_marginals
        from workbench.model.tpgmm import TrainingSet

        self._check_params()
        training = TrainingSet.from_demos(demos)
        n_points, n_frames = training.available.shape
        d = training.data.shape[1]
        min_evidence = self._min_evidence(d)
        check_time_bins(training.data[:, 0], int(self.n_components))
        prior = frame_marginals(training, self.reg)
        check_spread(prior, self.reg_mode)
        priors, means, covs, evidence, history = self._reference_em(training, prior)
        self.priors_, self.means_, self.covariances_ = priors, means, covs
        self.frame_evidence_ = evidence.evidence.T.copy()
        self.min_evidence_ = min_evidence
        self.demo_evidence_ = evidence.demos.T.copy()
        self.evidence_share_ = np.minimum(
            np.clip(self.frame_evidence_ / min_evidence, 0.0, 1.0), evidence.demo_share.T
        )
        self.n_iter_ = len(history)
        self.converged_ = is_settled(history, self.tol)
        self.log_likelihood_history_ = np.asarray(history)
        self.log_likelihood_ = float(self._reference_e_step(training, priors, means, covs)[1])
        self.n_frames_ = n_frames
        self.n_features_ = d
        self.data_min_, self.data_max_ = training.data.min(0), training.data.max(0)
        self.reg_diagonal_ = self._reg_diagonal(prior)
        self.n_live_components_ = int(np.sum(priors * n_points >= 1.0))
        self.frame_relevance_ = frame_relevance(self, demos)
        self._warn_fit_problems()
        return self

    def _reference_em(self, training, prior):
        from workbench.model.convergence import should_stop

        priors, means, covs, evidence = self._reference_initialise(training, prior)
        history = []
        for _ in range(int(self.max_iter)):
            gamma, ll = self._reference_e_step(training, priors, means, covs)
            history.append(ll)
            current = (means, covs)
            priors, means, covs, evidence = self._reference_m_step(training, gamma, prior)
            if training.pose is not None:
                means, covs = deconvolve(
                    training.pose, training.centred, training.centre, gamma, current, (means, covs),
                    training.available,
                )
            if should_stop(history, self.tol, int(self.min_iter), self.stopping):
                break
        return priors, means, covs, evidence, history

    def _reference_initialise(self, training, prior):
        time = training.data[:, 0]
        edges = np.linspace(time.min(), time.max(), self.n_components + 1)
        member = (time[:, None] >= edges[:-1]) & (time[:, None] < edges[1:])
        counts = member.sum(0).astype(float)
        stats = weighted_frame_statistics(
            member.astype(float), training, prior.scale, self._reg_diagonal(prior),
            self._min_evidence(training.data.shape[1]), ddof=1.0, mask=training.available,
            min_demos=self._min_demonstrations(),
        )
        return counts / counts.sum(), stats.means, stats.covariances, stats

    def _reference_log_components(self, training, means, covs):
        n_points = training.n_points
        n_frames, k, d = means.shape
        out = np.empty((n_points, k))
        chunks = chunk_slices(n_points, points_per_chunk(k, n_frames, d))
        if self.e_step == "paper":
            local = LocalPrecisions.from_model(means, covs)
            for part in chunks:
                out[part] = log_product_densities(
                    training.groups, local, training.data, part.start, part.stop
                )
            return out
        inv_chol, logdet = inverse_cholesky(covs, "local covariance Z^Sigma")
        precision = np.swapaxes(inv_chol, -1, -2) @ inv_chol
        centred_means = means - training.centre[:, None, :]
        weighted_means = (precision @ centred_means[..., None])[..., 0]
        flat_precision = np.swapaxes(precision.reshape(n_frames, k, d * d), 1, 2)
        constant = (centred_means * weighted_means).sum(-1)[:, None, :] + logdet[:, None, :] + d * LOG_2PI
        seen = training.available.astype(float)
        for part in chunks:
            centred = training.centred[:, part]
            outer = (centred[..., :, None] * centred[..., None, :]).reshape(*centred.shape[:2], -1)
            quad = outer @ flat_precision - 2.0 * centred @ np.swapaxes(weighted_means, 1, 2)
            per_frame = -0.5 * (quad + constant)
            out[part] = (seen[part].T[:, :, None] * per_frame).sum(0)
        return out

    def _reference_e_step(self, training, priors, means, covs):
        from workbench.model.pose_training import log_components as pose_log_components

        log_prior = np.log(np.maximum(priors, np.finfo(float).tiny))
        joint = self._reference_log_components(training, means, covs)
        if training.pose is not None:
            joint[training.pose.rows] = pose_log_components(
                training.pose, training.data, means, covs, self.e_step
            )
        joint += log_prior
        log_norm = logsumexp(joint, axis=1, keepdims=True)
        joint -= log_norm
        return np.exp(joint, out=joint), float(log_norm.mean())

    def _reference_m_step(self, training, gamma, prior):
        stats = weighted_frame_statistics(
            gamma, training, prior.scale, self._reg_diagonal(prior),
            self._min_evidence(training.data.shape[1]), mask=training.available,
            min_demos=self._min_demonstrations(),
        )
        return gamma.sum(0) / training.n_points, stats.means, stats.covariances, stats
