"""Hostile and broken files end in one clear line, quickly and in bounded memory (never a
traceback, a block on a FIFO or an endless read of a device)."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from workbench import io
from workbench.tasks import dust


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> tuple[dict, dict]:
    """The arrays and the sidecar of a small, valid dataset file."""
    folder = tmp_path_factory.mktemp("good")
    path = io.save_dataset(folder / "good.npz", dust.generate_dataset(n=2, seed=1))
    with np.load(path) as npz:
        arrays = {key: npz[key] for key in npz.files}
    return arrays, json.loads(path.with_suffix(".json").read_text())


def _pair(folder: Path, arrays: dict, sidecar: dict | str, name: str = "set") -> Path:
    path = folder / f"{name}.npz"
    np.savez(path, **arrays)
    text = sidecar if isinstance(sidecar, str) else json.dumps(sidecar)
    path.with_suffix(".json").write_text(text)
    return path


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True,
                          timeout=timeout)


def _one_line_error(done: subprocess.CompletedProcess, expected: str) -> None:
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert expected in lines[0]


def test_an_npz_linked_to_a_device_is_refused_before_it_is_read(tmp_path, saved):
    path = _pair(tmp_path, *saved)
    path.unlink()
    path.symlink_to("/dev/zero")
    with pytest.raises(ValueError, match="is a device, not a regular file"):
        io.load_dataset(path)


def test_a_fifo_is_refused_without_blocking(tmp_path, saved):
    path = _pair(tmp_path, *saved)
    path.unlink()
    os.mkfifo(path)  # opening it for reading would block until a writer came
    _one_line_error(_cli("fit", str(path), "--out", str(tmp_path / "m.npz")), "is a FIFO")


def test_a_sidecar_linked_to_a_device_or_nested_too_deep_is_refused(tmp_path, saved):
    arrays, sidecar = saved
    deep = _pair(tmp_path, arrays, "[" * 100_000 + "]" * 100_000, name="deep")
    with pytest.raises(ValueError, match="deep.json is nested too deeply"):
        io.load_dataset(deep)
    linked = _pair(tmp_path, arrays, sidecar, name="linked")
    linked.with_suffix(".json").unlink()
    linked.with_suffix(".json").symlink_to("/dev/zero")
    with pytest.raises(ValueError, match="linked.json: is a device"):
        io.load_dataset(linked)


def _npy_header(shape: tuple[int, ...]) -> bytes:
    """A version 1.0 ``.npy`` header for little-endian float64 of ``shape`` (the format's spec)."""
    text = f"{{'descr': '<f8', 'fortran_order': False, 'shape': {shape!r}, }}"
    text += " " * (-(10 + len(text) + 1) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text.encode("latin1")


def test_a_truncated_array_is_called_truncated_not_an_object_array(tmp_path, saved):
    arrays, sidecar = saved
    path = _pair(tmp_path, {k: v for k, v in arrays.items() if k != "data"}, sidecar)
    with zipfile.ZipFile(path, "a") as archive:  # 'data' says 1000 x 5 floats and holds 7
        archive.writestr("data.npy", _npy_header((1000, 5)) + np.zeros(7).tobytes())
    with pytest.raises(ValueError, match=r"array 'data' is truncated or corrupt.*\(1000, 5\)"):
        io.load_dataset(path)


def test_an_archive_larger_than_the_limit_is_refused_before_it_is_loaded(tmp_path, saved, monkeypatch):
    arrays, sidecar = saved
    path = _pair(tmp_path, arrays, sidecar)
    total = sum(array.nbytes for array in arrays.values())
    monkeypatch.setattr(io.files, "MAX_ARRAY_BYTES", total - 1)  # (1 GiB in use: too slow to write)
    loads = []
    monkeypatch.setattr(np, "load", lambda *a, **k: loads.append(a))
    with pytest.raises(ValueError, match="more than 0 MiB of arrays"):
        io.load_dataset(path)
    assert loads == []
    monkeypatch.setattr(io.files, "MAX_ARRAY_BYTES", total)
    monkeypatch.undo()
    assert len(io.load_dataset(path).demos) == 2


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"n_steps": 10**9}, "n_steps must be a whole number from 2 to"),
        ({"workspace": [[0.0, 1e300], [0.0, 1.0]]}, "workspace must be finite numbers"),
        ({"time_range": [0.0, 1e400]}, "time_range must be finite numbers"),
    ],
)
def test_a_task_with_absurd_sizes_is_refused_in_one_line(tmp_path, saved, change, expected):
    arrays, sidecar = saved
    sidecar = dict(sidecar, task=dict(dust.TASK.to_json(), **change))  # (a named task has no copy)
    text = json.dumps(sidecar).replace("Infinity", "1e400")  # the JSON a hostile writer sends
    path = _pair(tmp_path, arrays, text)
    _one_line_error(_cli("fit", str(path), "--out", str(tmp_path / "m.npz")), expected)


def test_an_empty_or_device_mat_file_is_one_line(tmp_path):
    empty = tmp_path / "empty.mat"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.mat: not a readable MATLAB file"):
        io.load_dataset(empty)
    zero = tmp_path / "zero.mat"
    zero.symlink_to("/dev/zero")
    _one_line_error(_cli("fit", str(zero), "--out", str(tmp_path / "m.npz")), "is a device")


def test_a_matlab_v73_file_says_how_to_resave_it(tmp_path):
    # The 128-byte MAT header of a v7.3 file: text, subsystem offset, version 0x0200, 'IM'.
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116, b" ") + bytes(8) + b"\x00\x02IM"
    path = tmp_path / "v73.mat"
    path.write_bytes(header + bytes(512))
    with pytest.raises(ValueError, match=r"MATLAB v7\.3 file.*save\(\.\.\., '-v7'\)") as caught:
        io.load_dataset(path)
    assert "h5py" not in str(caught.value)
