"""What a user takes home from the browser: the current reproduction as CSV, the training set as
one ``.zip`` of its ``.npz`` + ``.json`` pair."""

from __future__ import annotations

import io as _io
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.io.datasets import save_dataset
from workbench.model import Reproduction
from workbench.tasks.demoset import DemoSet

__all__ = ["dataset_zip", "reproduction_csv"]


def reproduction_csv(rep: Reproduction, output_names: Sequence[str], frame_names: Sequence[str]) -> str:
    """The reproduction as CSV text: one row per step with ``t``, the mean of each output, its
    standard deviation (the square root of the covariance's diagonal), ``log10_precision``
    (Fig. 8) and each frame's importance (eqs 8-10).

    Parameters
    ----------
    rep : Reproduction with ``t (T,)``, ``mean (T, D)``, ``covariance (T, D, D)``,
        ``log_precision (T,)`` (natural log) and ``importance (T, P)``
    output_names : (D,) names; frame_names : (P,) names
    """
    sd = np.sqrt(np.einsum("tii->ti", rep.covariance))
    log10_precision = np.asarray(rep.log_precision) / np.log(10.0)
    columns = [np.asarray(rep.t)[:, None], rep.mean, sd, log10_precision[:, None], rep.importance]
    header = ["t", *output_names, *(f"{n}_sd" for n in output_names), "log10_precision",
              *(f"importance_{n}" for n in frame_names)]
    buffer = _io.StringIO()
    np.savetxt(buffer, np.hstack(columns), delimiter=",", header=",".join(header), comments="",
               fmt="%.10g")
    return buffer.getvalue()


def dataset_zip(demoset: DemoSet, stem: str = "dataset") -> bytes:
    """The set as ``stem.npz`` + ``stem.json`` in one zip archive (``workbench serve`` reads the
    pair once unpacked)."""
    with tempfile.TemporaryDirectory() as folder:
        path = save_dataset(Path(folder) / f"{stem}.npz", demoset)
        buffer = _io.BytesIO()
        with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for member in (path, path.with_suffix(".json")):
                archive.write(member, member.name)
    return buffer.getvalue()
