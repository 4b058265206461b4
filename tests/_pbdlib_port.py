"""An independent numpy port of pbdlib-matlab's TP-GMM pipeline, for the conformance tests.

Ported line by line from pbdlib-matlab (``demos/demo_TPGMR01.m``, ``m_fcts/init_tensorGMM_timeBased.m``,
``m_fcts/EM_tensorGMM.m``, ``m_fcts/gaussPDF.m``), in pbdlib's own layout and arithmetic: the data
tensor is ``Data (D, P, N)``, densities are computed in the linear domain with ``realmin`` guards as
pbdlib does, covariances with explicit inverses. It reads the ``.mat`` files with scipy itself and
shares no code with ``workbench`` (the point is to check the workbench against it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.io

REALMIN = np.finfo(float).tiny  # MATLAB's realmin


@dataclass
class PbdlibModel:
    """pbdlib's ``model`` struct: ``Priors (K,)``, ``Mu (D, P, K)``, ``Sigma (D, D, P, K)``."""

    nbStates: int
    nbFrames: int
    nbVar: int
    params_diagRegFact: float = 1e-4
    params_nbMinSteps: int = 5
    params_nbMaxSteps: int = 100
    params_maxDiffLL: float = 1e-5
    Priors: np.ndarray = field(default=None)
    Mu: np.ndarray = field(default=None)
    Sigma: np.ndarray = field(default=None)
    LL: list = field(default_factory=list)
    nbIter: int = 0


def load_samples(path: Path) -> list[dict]:
    """``s(n).Data0 (D, T)`` and ``s(n).p(m).A``, ``.b`` of ``Data02.mat``."""
    s = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)["s"]
    return [
        {"Data0": np.array(sample.Data0, dtype=float),
         "p": [{"A": np.array(p.A, dtype=float), "b": np.array(p.b, dtype=float)} for p in sample.p]}
        for sample in s
    ]


def load_task_params(path: Path) -> list[list[dict]]:
    """``taskParams(n).p(m).A``, ``.b`` of ``taskParams.mat``."""
    situations = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)["taskParams"]
    return [
        [{"A": np.array(p.A, dtype=float), "b": np.array(p.b, dtype=float)} for p in situation.p]
        for situation in situations
    ]


def gauss_pdf(data: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``gaussPDF.m``: ``data (nbVar, nbData)`` -> ``(nbData,)``."""
    nb_var = data.shape[0]
    diff = data - mu[:, None]
    prob = np.sum(np.linalg.solve(sigma, diff) * diff, axis=0)
    return np.exp(-0.5 * prob) / np.sqrt((2 * np.pi) ** nb_var * abs(np.linalg.det(sigma)) + REALMIN)


def observations(samples: list[dict], model: PbdlibModel, time_scale: float = 0.1) -> np.ndarray:
    """``Data (D, P, N)``: each demonstration seen from each frame, time scaled first (demo_TPGMR01)."""
    nb_data = samples[0]["Data0"].shape[1]
    data = np.zeros((model.nbVar, model.nbFrames, len(samples) * nb_data))
    for n, sample in enumerate(samples):
        sample["Data0"][0, :] = sample["Data0"][0, :] * time_scale
        for m in range(model.nbFrames):
            p = sample["p"][m]
            data[:, m, n * nb_data:(n + 1) * nb_data] = np.linalg.solve(
                p["A"], sample["Data0"] - p["b"][:, None]
            )
    return data


def init_tensor_gmm_time_based(data: np.ndarray, model: PbdlibModel) -> PbdlibModel:
    """``init_tensorGMM_timeBased.m``: equal time bins on the flattened ``(D * P, N)`` data."""
    diag_reg = 1e-4
    d, p, n = data.shape
    data_all = data.transpose(1, 0, 2).reshape(d * p, n)  # MATLAB reshape is column-major
    timing_sep = np.linspace(data_all[0].min(), data_all[0].max(), model.nbStates + 1)
    mu = np.zeros((d * p, model.nbStates))
    sigma = np.zeros((d * p, d * p, model.nbStates))
    priors = np.zeros(model.nbStates)
    for i in range(model.nbStates):
        idtmp = np.flatnonzero((data_all[0] >= timing_sep[i]) & (data_all[0] < timing_sep[i + 1]))
        mu[:, i] = data_all[:, idtmp].mean(axis=1)
        sigma[:, :, i] = np.cov(data_all[:, idtmp]) + np.eye(d * p) * diag_reg
        priors[i] = len(idtmp)
    model.Priors = priors / priors.sum()
    model.Mu = np.zeros((d, p, model.nbStates))
    model.Sigma = np.zeros((d, d, p, model.nbStates))
    for m in range(p):
        for i in range(model.nbStates):
            block = slice(m * d, (m + 1) * d)
            model.Mu[:, m, i] = mu[block, i]
            model.Sigma[:, :, m, i] = sigma[block, block, i]
    return model


def _compute_gamma(data: np.ndarray, model: PbdlibModel) -> tuple[np.ndarray, np.ndarray]:
    """``computeGamma`` of ``EM_tensorGMM.m``: ``Lik (K, N)`` (priors included) and ``GAMMA``."""
    nb_data = data.shape[2]
    lik = np.ones((model.nbStates, nb_data))
    for i in range(model.nbStates):
        for m in range(model.nbFrames):
            lik[i] *= gauss_pdf(data[:, m, :], model.Mu[:, m, i], model.Sigma[:, :, m, i])
        lik[i] *= model.Priors[i]
    return lik, lik / (lik.sum(axis=0) + REALMIN)


def em_tensor_gmm(data: np.ndarray, model: PbdlibModel, dense_diag: bool = True) -> PbdlibModel:
    """``EM_tensorGMM.m``; ``model.LL`` is the average log-likelihood of each iteration.

    ``dense_diag`` writes ``DataTmp * diag(GAMMA2(i,:)) * DataTmp'`` literally, with a dense
    ``(N, N)`` diagonal (the conformance tests); False writes it as a broadcast product, what a
    numpy port would write (the benchmark's timing)."""
    nb_data = data.shape[2]
    model.LL = []
    for nb_iter in range(1, model.params_nbMaxSteps + 1):
        lik, gamma = _compute_gamma(data, model)
        gamma2 = gamma / gamma.sum(axis=1, keepdims=True)
        for i in range(model.nbStates):
            model.Priors[i] = gamma[i].sum() / nb_data
            for m in range(model.nbFrames):
                data_mat = data[:, m, :]
                model.Mu[:, m, i] = data_mat @ gamma2[i]
                data_tmp = data_mat - model.Mu[:, m, i][:, None]
                scatter = data_tmp @ np.diag(gamma2[i]) if dense_diag else data_tmp * gamma2[i]
                model.Sigma[:, :, m, i] = (
                    scatter @ data_tmp.T + np.eye(data_tmp.shape[0]) * model.params_diagRegFact
                )
        model.LL.append(np.sum(np.log(lik.sum(axis=0))) / lik.shape[1])
        model.nbIter = nb_iter
        if nb_iter > model.params_nbMinSteps and (
            model.LL[-1] - model.LL[-2] < model.params_maxDiffLL
            or nb_iter == model.params_nbMaxSteps - 1
        ):
            return model
    return model


def gmr_per_frame(model: PbdlibModel, data_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``%REPROS`` block of demo_TPGMR01: ``MuGMR (D-1, T, P)``, ``SigmaGMR (D-1, D-1, T, P)``."""
    inp, out = 0, slice(1, model.nbVar)
    nb_out = model.nbVar - 1
    nb_data = data_in.shape[0]
    mu_gmr = np.zeros((nb_out, nb_data, model.nbFrames))
    sigma_gmr = np.zeros((nb_out, nb_out, nb_data, model.nbFrames))
    for m in range(model.nbFrames):
        h = np.zeros((model.nbStates, nb_data))
        for i in range(model.nbStates):
            mu_in = np.array([model.Mu[inp, m, i]])
            sigma_in = np.array([[model.Sigma[inp, inp, m, i]]])
            h[i] = model.Priors[i] * gauss_pdf(data_in[None, :], mu_in, sigma_in)
        h = h / (h.sum(axis=0) + REALMIN)
        for t in range(nb_data):
            mu_tmp = np.zeros((nb_out, model.nbStates))
            for i in range(model.nbStates):
                s = model.Sigma[:, :, m, i]
                mu_tmp[:, i] = model.Mu[out, m, i] + s[out, inp] / s[inp, inp] * (
                    data_in[t] - model.Mu[inp, m, i]
                )
                mu_gmr[:, t, m] += h[i, t] * mu_tmp[:, i]
            for i in range(model.nbStates):
                s = model.Sigma[:, :, m, i]
                sigma_tmp = s[out, out] - np.outer(s[out, inp], s[inp, out]) / s[inp, inp]
                sigma_gmr[:, :, t, m] += h[i, t] * (sigma_tmp + np.outer(mu_tmp[:, i], mu_tmp[:, i]))
            sigma_gmr[:, :, t, m] += (
                -np.outer(mu_gmr[:, t, m], mu_gmr[:, t, m]) + np.eye(nb_out) * model.params_diagRegFact
            )
    return mu_gmr, sigma_gmr


def reproduce(mu_gmr: np.ndarray, sigma_gmr: np.ndarray, p: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """The ``%REPROS + NEW REPROS`` block for one situation ``p``: ``Data (D-1, T)``,
    ``Sigma (D-1, D-1, T)`` from the product of the frames' mapped Gaussians."""
    nb_out, nb_data, nb_frames = mu_gmr.shape
    mu_tmp = np.zeros((nb_out, nb_data, nb_frames))
    sigma_tmp = np.zeros((nb_out, nb_out, nb_data, nb_frames))
    for m in range(nb_frames):
        a, b = p[m]["A"][1:, 1:], p[m]["b"][1:]
        mu_tmp[:, :, m] = a @ mu_gmr[:, :, m] + b[:, None]
        for t in range(nb_data):
            sigma_tmp[:, :, t, m] = a @ sigma_gmr[:, :, t, m] @ a.T
    out_data = np.zeros((nb_out, nb_data))
    out_sigma = np.zeros((nb_out, nb_out, nb_data))
    for t in range(nb_data):
        sigma_p = np.zeros((nb_out, nb_out))
        mu_p = np.zeros(nb_out)
        for m in range(nb_frames):
            sigma_p += np.linalg.inv(sigma_tmp[:, :, t, m])
            mu_p += np.linalg.solve(sigma_tmp[:, :, t, m], mu_tmp[:, t, m])
        out_sigma[:, :, t] = np.linalg.inv(sigma_p)
        out_data[:, t] = out_sigma[:, :, t] @ mu_p
    return out_data, out_sigma


@dataclass
class DemoTPGMR01:
    """What ``demo_TPGMR01.m`` computes on Data02 (K = 3, 2 frames, reg 1e-4, time x 0.1)."""

    samples: list[dict]
    model: PbdlibModel
    data_in: np.ndarray  # (T,) the reproduction times, s(1).Data0(1,:) after scaling
    init: PbdlibModel  # the model after init_tensorGMM_timeBased, before EM
    mu_gmr: np.ndarray
    sigma_gmr: np.ndarray


def demo_tpgmr01(data02: Path) -> DemoTPGMR01:
    samples = load_samples(data02)
    model = PbdlibModel(nbStates=3, nbFrames=2, nbVar=3, params_diagRegFact=1e-4)
    data = observations(samples, model)
    model = init_tensor_gmm_time_based(data, model)
    init = PbdlibModel(3, 2, 3, Priors=model.Priors.copy(), Mu=model.Mu.copy(), Sigma=model.Sigma.copy())
    model = em_tensor_gmm(data, model)
    data_in = samples[0]["Data0"][0, :].copy()
    mu_gmr, sigma_gmr = gmr_per_frame(model, data_in)
    return DemoTPGMR01(samples, model, data_in, init, mu_gmr, sigma_gmr)
