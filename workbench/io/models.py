"""Fitted-model files: ``save_model`` writes a fitted TPGMM (with what it knows about its evidence,
input range and regularisation) as an ``.npz`` + ``.json`` pair, and ``load_model`` checks the
pair and rebuilds the model so it reproduces exactly as the one that was saved.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from workbench import __version__
from workbench.io.files import (
    FORMAT_VERSION,
    MODEL_FORMAT,
    _names,
    _npz_path,
    _read_pair,
    _require,
    _require_side,
    _shape,
    _write_pair,
)
from workbench.model import TPGMM
from workbench.model.settings import check_settings
from workbench.tasks.registry import task_named
from workbench.tasks.task import Task

# -- models --------------------------------------------------------------------------------------

_MODEL_ARRAYS = (
    "priors",
    "means",
    "covariances",
    "n_iter",
    "converged",
    "log_likelihood",
    "log_likelihood_history",
    "frame_names",
)
_EVIDENCE_ARRAYS = (
    "frame_evidence", "evidence_share", "min_evidence", "n_live_components", "data_min", "data_max",
    "reg_diagonal", "frame_relevance",
)
"""Fitted attributes (without the trailing ``_``) saved when the model has them: what the model
knows about its evidence, its input range and its regularisation. Older files lack them; such a
model counts as having plenty of evidence, no input range and ``reg * I``."""


def _fitted_arrays(model: TPGMM, frame_names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The ``.npz`` arrays of a fitted model: its Gaussians, its fit's record, and what it
    knows about its evidence, input range and regularisation."""
    arrays = {
        "priors": np.asarray(model.priors_, dtype=float),
        "means": np.asarray(model.means_, dtype=float),
        "covariances": np.asarray(model.covariances_, dtype=float),
        "n_iter": np.asarray(int(model.n_iter_)),
        "converged": np.asarray(bool(model.converged_)),
        "log_likelihood": np.asarray(float(model.log_likelihood_)),
        "log_likelihood_history": np.asarray(model.log_likelihood_history_, dtype=float),
        "frame_names": np.array(frame_names),
    }
    for name in _EVIDENCE_ARRAYS:
        if hasattr(model, name + "_"):
            arrays[name] = np.asarray(getattr(model, name + "_"))
    return arrays


def save_model(path: str | Path, model: TPGMM, meta: Mapping | None = None) -> Path:
    """Write a fitted TPGMM to ``path`` (``.npz``) and its sidecar (``.json``).

    Parameters
    ----------
    path : str or Path ending in ``.npz``
    model : fitted TPGMM
    meta : mapping, optional
        JSON-serialisable information stored in the sidecar and returned by ``load_model``; its
        ``frame_names``, ``output_names`` and ``output_units`` (if given) describe the model,
        ``reference_yaws`` lets a reproduction choose angle branches near the training data, and
        ``task`` (a task description, ``Task.to_json()``) lets the model be used without its
        dataset (:func:`model_task`).

    Returns
    -------
    Path of the ``.npz`` file.
    """
    path = _npz_path(path, "model")
    if not isinstance(model, TPGMM) or not hasattr(model, "priors_"):
        raise ValueError(f"model {path}: expected a fitted TPGMM; call fit(demos) before saving")
    meta = dict(meta or {})
    P, K, d = model.means_.shape
    frame_names = tuple(meta.get("frame_names") or (f"frame_{j + 1}" for j in range(P)))
    output_names = tuple(meta.get("output_names") or (f"x{i + 1}" for i in range(d - 1)))
    output_units = tuple(meta.get("output_units") or ("",) * (d - 1))
    if len(frame_names) != P or len(output_names) != d - 1 or len(output_units) != d - 1:
        raise ValueError(
            f"model {path}: meta names do not fit the model ({P} frames, {d - 1} outputs): "
            f"frame_names={list(frame_names)}, output_names={list(output_names)}"
        )
    meta.update(frame_names=frame_names, output_names=output_names, output_units=output_units)
    arrays = _fitted_arrays(model, frame_names)
    sidecar = {
        "format": MODEL_FORMAT,
        "format_version": FORMAT_VERSION,
        "workbench_version": __version__,
        "model": type(model).__name__,
        "params": model.get_params(),
        "n_components": K,
        "n_frames": P,
        "dim": d,
        "frame_names": frame_names,
        "output_names": output_names,
        "output_units": output_units,
        "n_iter": int(model.n_iter_),
        "converged": bool(model.converged_),
        "log_likelihood": float(model.log_likelihood_),
        "meta": meta,
    }
    _write_pair(path, arrays, sidecar)
    return path


def load_model(path: str | Path) -> tuple[TPGMM, dict]:
    """Read a model written by ``save_model`` and rebuild the fitted TPGMM.

    Returns
    -------
    model : TPGMM with ``priors_``, ``means_``, ``covariances_``, ``n_iter_``, ``converged_``,
        ``log_likelihood_``, ``log_likelihood_history_``, ``n_frames_``, ``n_features_`` set, so
        ``reproduce`` gives the same result as the model that was saved.
    meta : dict, the ``meta`` given to ``save_model`` with ``frame_names``, ``output_names`` and
        ``output_units`` filled in.
    """
    what = "model"
    path = _npz_path(path, what)
    arrays, side = _read_pair(path, what, MODEL_FORMAT)
    _require(arrays, _MODEL_ARRAYS, path, what)
    _require_side(side, ("params", "frame_names", "meta"), path, what)
    priors, means, covs = _gaussians(arrays, path, what)
    P, K, d = means.shape
    frame_names = _names(side["frame_names"], "frame_names", path, what)
    if frame_names != _names(arrays["frame_names"], "frame_names", path, what) or len(frame_names) != P:
        raise ValueError(
            f"{what} {path}: sidecar frame names {list(frame_names)} do not match the arrays "
            f"({list(arrays['frame_names'])}, {P} frames); the .json does not belong to this .npz"
        )
    model = _unfitted(side["params"], K, path, what)
    model.priors_ = priors.astype(float)
    model.means_ = means.astype(float)
    model.covariances_ = covs.astype(float)
    model.n_iter_ = int(arrays["n_iter"])
    model.converged_ = bool(arrays["converged"])
    model.log_likelihood_ = float(arrays["log_likelihood"])
    model.log_likelihood_history_ = np.asarray(arrays["log_likelihood_history"], dtype=float)
    model.n_frames_ = P
    model.n_features_ = d
    _restore_evidence(model, arrays, (K, P, d), path, what)
    meta = side["meta"] if isinstance(side["meta"], dict) else {}
    meta = dict(meta)
    meta.setdefault("frame_names", list(frame_names))
    meta.setdefault("output_names", side.get("output_names", [f"x{i + 1}" for i in range(d - 1)]))
    meta.setdefault("output_units", side.get("output_units", [""] * (d - 1)))
    return model, meta


def _gaussians(arrays: Mapping[str, np.ndarray], path: Path, what: str):
    """The checked ``priors (K,)``, ``means (P, K, d)``, ``covariances (P, K, d, d)``: finite,
    priors a distribution, covariances symmetric positive definite."""
    priors, means, covs = arrays["priors"], arrays["means"], arrays["covariances"]
    if means.ndim != 3:
        raise ValueError(f"{what} {path}: array 'means' must be (P, K, d), got shape {means.shape}")
    P, K, d = means.shape
    _shape(priors, (K,), "priors", path, what)
    _shape(covs, (P, K, d, d), "covariances", path, what)
    for name, array in (("priors", priors), ("means", means), ("covariances", covs)):
        if not np.issubdtype(array.dtype, np.floating) or not np.all(np.isfinite(array)):
            raise ValueError(f"{what} {path}: array {name!r} must hold finite floats")
    if np.any(priors < 0) or not np.isclose(priors.sum(), 1.0, atol=1e-8):
        raise ValueError(f"{what} {path}: 'priors' must be non-negative and sum to 1, got {priors}")
    if not np.allclose(covs, np.swapaxes(covs, -1, -2), atol=1e-10):
        raise ValueError(f"{what} {path}: 'covariances' are not symmetric")
    if np.any(np.linalg.eigvalsh(covs) <= 0):
        raise ValueError(f"{what} {path}: 'covariances' are not positive definite")
    return priors, means, covs


def _unfitted(params: object, K: int, path: Path, what: str) -> TPGMM:
    """A TPGMM with the sidecar's ``params`` (each checked by its setting's spec) and ``K`` components."""
    if not isinstance(params, dict):
        raise ValueError(f"{what} {path}: sidecar 'params' must be an object")
    try:
        model = TPGMM(**params)
        check_settings(params)
    except TypeError as error:
        raise ValueError(f"{what} {path}: sidecar 'params' do not fit TPGMM ({error})") from None
    except ValueError as error:
        raise ValueError(f"{what} {path}: sidecar 'params': {error}") from None
    if model.n_components != K:
        raise ValueError(
            f"{what} {path}: params say n_components={model.n_components} but the arrays hold {K} components"
        )
    return model


def model_task(meta: Mapping) -> Task | None:
    """The task a model file carries: its ``meta["task"]`` (written by ``workbench fit``), else the
    task its dataset's meta names (older files of the dust task say ``"dust_sweep"``), else None
    (an older file of an inferred task: its dataset gives the task).

    ``ValueError`` when the description is malformed or its frames are not the model's.
    """
    value = meta.get("task")
    if isinstance(value, Mapping):
        task = Task.from_json(value)
    else:
        named = (meta.get("dataset_meta") or {}).get("task")
        task = task_named(named) if isinstance(named, str) else None
    if task is not None and list(task.frame_names) != list(meta.get("frame_names", task.frame_names)):
        raise ValueError(
            f"the model's task has frames {list(task.frame_names)}, not the model's "
            f"{list(meta['frame_names'])}"
        )
    return task


def _restore_evidence(
    model: TPGMM, arrays: Mapping[str, np.ndarray], sizes: tuple, path: Path, what: str
) -> None:
    """Set the saved evidence, input-range and regularisation attributes, checking their shapes."""
    K, P, d = sizes
    shapes = {
        "frame_evidence": (K, P), "evidence_share": (K, P), "min_evidence": (), "n_live_components": (),
        "data_min": (d,), "data_max": (d,), "reg_diagonal": (P, d), "frame_relevance": (P,),
    }
    for name, shape in shapes.items():
        if name not in arrays:
            continue
        value = arrays[name]
        _shape(value, shape, name, path, what)
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{what} {path}: array {name!r} must hold finite numbers")
        if name == "n_live_components":
            value = int(value)
        elif name == "min_evidence":
            value = float(value)
        else:
            value = value.astype(float)
        setattr(model, name + "_", value)
