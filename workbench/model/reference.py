"""Slow, obvious re-derivation of the paper's equations, one loop per index.

Used by the tests (against the vectorised core) and by the benchmark (as the speed baseline).
Written for reading, not speed: explicit inverses, ``scipy.stats`` densities, loops over time
steps, components and frames. The low-evidence widening (in points and in demonstrations) is
applied when ``widen_with = (demos, min_evidence, min_demos)`` is given (``widening``).
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp
from scipy.stats import multivariate_normal, norm


def product(mus: list[np.ndarray], sigmas: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Eq 2: product of Gaussians ``N(mu_j, Sigma_j)``."""
    precision = sum(np.linalg.inv(s) for s in sigmas)
    sigma = np.linalg.inv(precision)
    mu = sigma @ sum(np.linalg.inv(s) @ m for m, s in zip(mus, sigmas, strict=True))
    return mu, sigma


def _pose(pose_covariance, n: int, j: int, d: int) -> np.ndarray:
    """The covariance of frame ``j``'s origin at step ``n`` (zero without a pose covariance)."""
    return np.zeros((d, d)) if pose_covariance is None else np.asarray(pose_covariance)[n, j]


def step_product(A, b, available, means, covs, n: int, i: int, pose_covariance=None):
    """Eq 1 at step ``n`` for component ``i``: product over the available frames of step ``n``;
    a frame whose origin is known to ``pose_covariance[n, j]`` adds it to ``A Sigma A^T``."""
    mus, sigmas = [], []
    d = A.shape[-1]
    for j in range(A.shape[1]):
        if available[n, j]:
            mus.append(A[n, j] @ means[j, i] + b[n, j])
            sigmas.append(A[n, j] @ covs[j, i] @ A[n, j].T + _pose(pose_covariance, n, j, d))
    return product(mus, sigmas)


def e_step(data, A, b, available, priors, means, covs, kind="paper"):
    """Eq 3 (``kind="paper"``) or pbdlib's local-likelihood product (``"frames"``), in logs.

    Returns ``gamma (N, K)`` and the mean log-likelihood per point.
    """
    n_points, n_frames = available.shape
    n_comp = priors.shape[0]
    log_lik = np.zeros((n_points, n_comp))
    for n in range(n_points):
        for i in range(n_comp):
            if kind == "paper":
                mu, sigma = step_product(A, b, available, means, covs, n, i)
                log_density = multivariate_normal(mu, sigma).logpdf(data[n])
            else:
                log_density = 0.0
                for j in range(n_frames):
                    if available[n, j]:
                        local = np.linalg.inv(A[n, j]) @ (data[n] - b[n, j])
                        log_density += multivariate_normal(means[j, i], covs[j, i]).logpdf(local)
            log_lik[n, i] = np.log(priors[i]) + log_density
    log_norm = np.array([logsumexp(row) for row in log_lik])
    gamma = np.exp(log_lik - log_norm[:, None])
    return gamma, float(np.mean(log_norm))


def frame_scale(data, A, b, available):
    """``Psi_j``: the covariance (1/|W_j|) of frame ``j``'s observed local points plus the mean over
    ``W_j`` of ``A^-1 C A^-T``, ``C`` the covariance (1/N) of all the data. ``(P, d, d)``."""
    n_points, n_frames = available.shape
    d = data.shape[1]
    mean = sum(data[n] for n in range(n_points)) / n_points
    C = sum(np.outer(data[n] - mean, data[n] - mean) for n in range(n_points)) / n_points
    scale = np.zeros((n_frames, d, d))
    for j in range(n_frames):
        w = [n for n in range(n_points) if available[n, j]]
        local = [np.linalg.inv(A[n, j]) @ (data[n] - b[n, j]) for n in w]
        centre = sum(local) / len(w)
        spread = sum(np.outer(x - centre, x - centre) for x in local) / len(w)
        seen = sum(np.linalg.inv(A[n, j]) @ C @ np.linalg.inv(A[n, j]).T for n in w) / len(w)
        scale[j] = spread + seen
    return scale


def widening(weights, available, demos, min_evidence, min_demos=3.0):
    """The low-evidence widening factor of each frame's Gaussian of each component, ``(P, K)``:
    the larger of the point one, ``min_evidence / n_ij - 1`` (``n_ij`` the weight of the observed
    points, floored at ``1e-10 min_evidence``), and the demonstration one, ``1 / s - 1`` with
    ``s = (m_ij - 1) / (t_i - 1)`` clipped to ``[1e-10, 1]`` (1 when ``t_i <= 1``), ``m`` the
    effective number ``(sum_m c_m)^2 / sum_m c_m^2`` of the demonstrations' weights ``c_m`` and
    ``t_i = min(min_demos, m_i)``, ``m_i`` over all the component's points. ``demos (N,)`` is the
    demonstration of each point."""
    n_points, n_frames = available.shape
    n_comp = weights.shape[1]
    labels = sorted(set(int(m) for m in demos))

    def effective(c):
        total, squares = sum(c), sum(x * x for x in c)
        return total * total / squares if squares > 0 else 0.0

    out = np.zeros((n_frames, n_comp))
    for i in range(n_comp):
        m_i = effective([sum(weights[n, i] for n in range(n_points) if demos[n] == m) for m in labels])
        t_i = min(min_demos, m_i)
        for j in range(n_frames):
            n_ij = sum(weights[n, i] for n in range(n_points) if available[n, j])
            by_points = max(min_evidence / max(n_ij, 1e-10 * min_evidence) - 1.0, 0.0)
            c = [sum(weights[n, i] for n in range(n_points) if demos[n] == m and available[n, j])
                 for m in labels]
            share = 1.0 if t_i <= 1.0 else min(max((effective(c) - 1.0) / (t_i - 1.0), 1e-10), 1.0)
            out[j, i] = max(by_points, 1.0 / share - 1.0)
    return out


def _widened(covs, weights, data, A, b, available, widen_with):
    """``covs`` plus the widening times ``Psi_j`` when ``widen_with = (demos, min_evidence,
    min_demos)`` is given (else unchanged)."""
    if widen_with is None:
        return covs
    demos, min_evidence, min_demos = widen_with
    factor = widening(weights, available, demos, min_evidence, min_demos)
    scale = frame_scale(data, A, b, available)
    out = covs.copy()
    for j in range(covs.shape[0]):
        for i in range(covs.shape[1]):
            out[j, i] = covs[j, i] + factor[j, i] * scale[j]
    return out


def m_step(data, A, b, available, gamma, reg, widen_with=None):
    """Eq 4 with the sums over ``W_j`` only, plus ``reg * I`` (and, with ``widen_with = (demos,
    min_evidence, min_demos)``, the low-evidence widening of ``widening``)."""
    n_points, n_frames = available.shape
    n_comp = gamma.shape[1]
    d = data.shape[1]
    priors = gamma.sum(0) / n_points
    means = np.zeros((n_frames, n_comp, d))
    covs = np.zeros((n_frames, n_comp, d, d))
    for i in range(n_comp):
        for j in range(n_frames):
            w = [n for n in range(n_points) if available[n, j]]  # W_j
            total = sum(gamma[n, i] for n in w)
            mean = sum(gamma[n, i] * np.linalg.inv(A[n, j]) @ (data[n] - b[n, j]) for n in w) / total
            cov = np.zeros((d, d))
            for n in w:
                mu_tilde = A[n, j] @ mean + b[n, j]
                a_inv = np.linalg.inv(A[n, j])
                diff = data[n] - mu_tilde
                cov += gamma[n, i] * a_inv @ np.outer(diff, diff) @ a_inv.T
            means[j, i] = mean
            covs[j, i] = cov / total + reg * np.eye(d)
    return priors, means, _widened(covs, gamma, data, A, b, available, widen_with)


def initialise(data, A, b, available, n_comp, reg, widen_with=None):
    """Equal time intervals, sample covariance (N - 1) of the observed local points per bin (and
    the widening of ``widening`` with the bins' memberships as weights, given ``widen_with``)."""
    n_points, n_frames = available.shape
    d = data.shape[1]
    t = data[:, 0]
    edges = np.linspace(t.min(), t.max(), n_comp + 1)
    priors = np.zeros(n_comp)
    means = np.zeros((n_frames, n_comp, d))
    covs = np.zeros((n_frames, n_comp, d, d))
    for i in range(n_comp):
        in_bin = [n for n in range(n_points) if edges[i] <= t[n] < edges[i + 1]]
        priors[i] = len(in_bin)
        for j in range(n_frames):
            local = np.array(
                [np.linalg.inv(A[n, j]) @ (data[n] - b[n, j]) for n in in_bin if available[n, j]]
            )
            means[j, i] = local.mean(0)
            covs[j, i] = np.cov(local.T, ddof=1) + reg * np.eye(d)
    member = np.array(
        [[float(edges[i] <= t[n] < edges[i + 1]) for i in range(n_comp)] for n in range(n_points)]
    )
    return priors / priors.sum(), means, _widened(covs, member, data, A, b, available, widen_with)


def settled(history, tol, window=5):
    """The log-likelihood stayed within ``tol`` of itself over its last ``window`` changes: every
    pair of the last ``window + 1`` values differs by less than ``tol``."""
    if len(history) < window + 1:
        return False
    last = history[len(history) - window - 1:]
    return all(abs(x - y) < tol for x in last for y in last)


def fit(data, A, b, available, n_comp, reg=1e-4, kind="paper", max_iter=100, min_iter=5, tol=1e-5,
        stopping="settled", widen_with=None):
    """EM stopped when the log-likelihood has settled (``stopping="settled"``) or by pbdlib's rule
    ``LL_k - LL_{k-1} < tol`` (``"pbdlib"``). Returns ``priors, means, covs, n_iter, history``."""
    priors, means, covs = initialise(data, A, b, available, n_comp, reg, widen_with)
    history = []
    for iteration in range(1, max_iter + 1):
        gamma, ll = e_step(data, A, b, available, priors, means, covs, kind)
        history.append(ll)
        priors, means, covs = m_step(data, A, b, available, gamma, reg, widen_with)
        if iteration > max(min_iter, 1):
            if stopping == "pbdlib" and history[-1] - history[-2] < tol:
                break
            if stopping == "settled" and settled(history, tol):
                break
    return priors, means, covs, iteration, history


def _condition(mu, sigma, t, inputs=(0,)):
    """``N(mu, sigma)`` conditioned on the coordinates ``inputs`` = ``t``: conditional mean and
    covariance of the other coordinates, in order."""
    i = list(inputs)
    o = [k for k in range(len(mu)) if k not in inputs]
    gain = sigma[np.ix_(o, i)] @ np.linalg.inv(sigma[np.ix_(i, i)])
    mean = mu[o] + gain @ (np.atleast_1d(t) - mu[i])
    return mean, sigma[np.ix_(o, o)] - gain @ sigma[np.ix_(i, o)]


def _evidence_weighted(weights, share, j):
    """A frame's own mixture weights ``w_i share_ij / sum_l w_l share_lj`` (``share`` (P, K) or None)."""
    if share is None:
        return weights
    weighted = np.array([weights[i] * share[j, i] for i in range(len(weights))])
    return weighted / weighted.sum()


def reproduce(t, A, b, available, priors, means, covs, covariance="paper", input_dims=(0,), share=None,
              pose_covariance=None):
    """Eqs 5-10 with ``fusion="components"``: mean, covariance, phi, importance, log precision.

    ``t`` is ``(T,)`` times or ``(T, I)`` values of the coordinates ``input_dims``; ``share``
    ``(P, K)`` (or None, plenty) weights each component's frame covariance in eq 9 by its evidence;
    ``pose_covariance (T, P, d, d)`` (or None) is added to each frame's ``A Sigma A^T``.
    """
    n_steps, n_frames = available.shape
    n_comp = priors.shape[0]
    inputs = list(input_dims)
    D = means.shape[-1] - len(inputs)
    x_all = np.asarray(t, dtype=float).reshape(n_steps, -1)
    out_mean = np.zeros((n_steps, D))
    out_cov = np.zeros((n_steps, D, D))
    phis = np.zeros((n_steps, n_comp))
    importance = np.zeros((n_steps, n_frames))
    for n in range(n_steps):
        x = x_all[n]
        products = [step_product(A, b, available, means, covs, n, i, pose_covariance) for i in range(n_comp)]
        act = np.array(
            [
                priors[i] * multivariate_normal(mu[inputs], s[np.ix_(inputs, inputs)]).pdf(x)
                for i, (mu, s) in enumerate(products)
            ]
        )
        phi = act / act.sum()
        phis[n] = phi
        conds = [_condition(mu, sigma, x, inputs) for mu, sigma in products]
        mean = sum(phi[i] * conds[i][0] for i in range(n_comp))
        if covariance == "paper":
            cov = sum(phi[i] ** 2 * conds[i][1] for i in range(n_comp))
        else:
            cov = sum(phi[i] * (conds[i][1] + np.outer(conds[i][0], conds[i][0])) for i in range(n_comp))
            cov = cov - np.outer(mean, mean)
        out_mean[n], out_cov[n] = mean, cov
        dets = np.zeros(n_frames)
        for j in range(n_frames):
            if available[n, j]:
                w = _evidence_weighted(phi, share, j)
                zero = np.zeros(means.shape[-1])
                pose = _pose(pose_covariance, n, j, len(zero))
                sigma_j = sum(
                    w[i] * _condition(zero, A[n, j] @ covs[j, i] @ A[n, j].T + pose, x * 0.0, inputs)[1]
                    for i in range(n_comp)
                )
                dets[j] = np.linalg.det(np.linalg.inv(sigma_j))  # eq 8 numerator
        importance[n] = dets / dets.sum()
    log_precision = np.log([np.linalg.det(np.linalg.inv(c)) for c in out_cov])
    return out_mean, out_cov, phis, importance, log_precision


def reproduce_frames(t, A, b, available, priors, means, covs, reg, covariance="moment"):
    """pbdlib ``demo_TPGMR01.m``: GMR on time in each frame, mapped, then the product over frames.

    Returns the mean ``(T, D)`` and covariance ``(T, D, D)``; see ``reproduce_frames_detailed``.
    """
    mean, cov, _, _, _ = reproduce_frames_detailed(t, A, b, available, priors, means, covs, reg, covariance)
    return mean, cov


def _own_time_weights(priors, means, covs, t):
    """A frame's GMR weights at time ``t``: ``h_i = pi_i N(t | mu_i,t, sigma_i,tt) / sum`` (``(K,)``)."""
    act = np.array([priors[i] * norm(means[i, 0], np.sqrt(covs[i, 0, 0])).pdf(t) for i in range(len(priors))])
    return act / act.sum()


def _pooled_time_weights(hs, trust, observed):
    """The time weights of one step from each observed frame's ``h`` (a list of ``(K,)``), by the
    evidence ``trust (P, K)``: ``c_i = sum_j tau_ij h_ij / sum_j tau_ij``, normalised over ``i``."""
    n_comp = len(hs[0])
    c = np.zeros(n_comp)
    for i in range(n_comp):
        total = sum(trust[j, i] for j in observed)
        c[i] = sum(trust[j, i] * h[i] for j, h in zip(observed, hs, strict=True)) / total
    return c / c.sum()


def reproduce_frames_detailed(t, A, b, available, priors, means, covs, reg, covariance="moment", share=None,
                              pose_covariance=None, time_trust=None):
    """``fusion="frames"`` with every output: mean, covariance, weights, importance, log precision.

    ``reg`` is a float or ``(P, d)`` array (its output part is added to each frame's GMR
    covariance); ``share`` ``(P, K)`` (or None, plenty) weights each component's mean and
    covariance in a frame by its evidence there (``weights`` stays the plain ``h``).

    ``weights[n]`` is the average over the observed frames of each frame's GMR weights ``h_{i,j}``,
    or with ``time_trust (P, K)`` (unless equal in every frame) their average by that evidence,
    renormalised, which every frame's GMR then uses in place of its own ``h``;
    ``importance[n, j]`` is eq 8 applied to the mapped per-frame covariances that are fused,
    ``|Sigma_j|^-1 / sum_l |Sigma_l|^-1`` over the observed frames (0 for a hidden one).
    """
    n_steps, n_frames = available.shape
    n_comp = priors.shape[0]
    D = means.shape[-1] - 1
    out_mean = np.zeros((n_steps, D))
    out_cov = np.zeros((n_steps, D, D))
    weights = np.zeros((n_steps, n_comp))
    importance = np.zeros((n_steps, n_frames))
    pooled = time_trust is not None and not all(
        time_trust[j, i] == time_trust[0, i] for j in range(n_frames) for i in range(n_comp)
    )
    for n in range(n_steps):
        mus, sigmas, observed = [], [], []
        own = {j: _own_time_weights(priors, means[j], covs[j], t[n]) for j in np.flatnonzero(available[n])}
        if pooled:
            common = _pooled_time_weights(list(own.values()), time_trust, list(own))
        for j in own:
            h = common if pooled else own[j]
            weights[n] += h
            w = _evidence_weighted(h, share, j)
            conds = [_condition(means[j, i], covs[j, i], t[n]) for i in range(n_comp)]
            m = sum(w[i] * conds[i][0] for i in range(n_comp))
            if covariance == "moment":
                s = sum(w[i] * (conds[i][1] + np.outer(conds[i][0], conds[i][0])) for i in range(n_comp))
                s = s - np.outer(m, m)
            else:
                s = sum(w[i] ** 2 * conds[i][1] for i in range(n_comp))
            s = s + np.diag(np.broadcast_to(reg, (n_frames, means.shape[-1]))[j][1:])
            a_out = A[n, j][1:, 1:]
            mus.append(a_out @ m + b[n, j][1:])
            sigmas.append(a_out @ s @ a_out.T + _pose(pose_covariance, n, j, means.shape[-1])[1:, 1:])
            observed.append(j)
        weights[n] /= len(observed)
        out_mean[n], out_cov[n] = product(mus, sigmas)
        dets = np.array([np.linalg.det(np.linalg.inv(sigma)) for sigma in sigmas])  # eq 8 numerators
        importance[n, observed] = dets / dets.sum()
    log_precision = np.log([np.linalg.det(np.linalg.inv(c)) for c in out_cov])
    return out_mean, out_cov, weights, importance, log_precision
