"""A saved model file carries its task: ``workbench reproduce`` and ``workbench execute`` work with
the model file alone, moved away from a dataset that no longer exists, for the dust task and for a
task inferred from data; older model files (without the task) still load and reproduce."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from _two_frames import two_frame_demos

from workbench import io
from workbench.cli import main
from workbench.tasks import dust
from workbench.tasks.demoset import DemoSet
from workbench.tasks.planar import with_task

K = 3  # small and quick; not the task's default


def _fit_and_move(tmp_path: Path, dataset: Path) -> Path:
    """Fit ``dataset`` into ``fitted/model.npz``, move the pair to ``moved/`` and delete the data."""
    fitted = tmp_path / "fitted" / "model.npz"
    assert main(["fit", str(dataset), "-k", str(K), "--out", str(fitted)]) == 0
    moved = tmp_path / "moved"
    moved.mkdir()
    for suffix in (".npz", ".json"):
        shutil.move(fitted.with_suffix(suffix), moved / f"model{suffix}")
    shutil.rmtree(dataset.parent)
    return moved / "model.npz"


@pytest.fixture
def dust_model(tmp_path) -> Path:
    dataset = tmp_path / "data" / "dust.npz"
    assert main(["demos", "--n", "4", "--seed", "1", "--out", str(dataset)]) == 0
    return _fit_and_move(tmp_path, dataset)


@pytest.fixture
def planar(tmp_path) -> tuple[Path, DemoSet]:
    """A model of a two-frame planar set whose sidecar names no task (the task is inferred)."""
    demoset = DemoSet(two_frame_demos(seed=5), ("start", "end"), ("x", "y"), ("", ""))
    dataset = io.save_dataset(tmp_path / "data" / "planar.npz", demoset)
    return _fit_and_move(tmp_path, dataset), with_task(demoset)


def test_a_moved_dust_model_reproduces_and_executes(dust_model, tmp_path, capsys):
    out = tmp_path / "rep.npz"
    argv = ["reproduce", str(dust_model), "--pose", "dust_1=0.5,0.3,20deg", "--hide", "dust_2"]
    assert main([*argv, "--out", str(out)]) == 0
    model, meta = io.load_model(dust_model)
    t = np.linspace(*dust.TASK.time_range, 200)
    poses = dict(dust.TASK.default_poses, dust_1=(0.5, 0.3, np.radians(20)))
    frames = dust.TASK.task_parameters(poses, t, {"dust_2": False}, meta["reference_yaws"])
    with np.load(out) as npz:
        np.testing.assert_allclose(npz["mean"], model.reproduce(t, frames).mean, atol=1e-12)
    run = tmp_path / "run.npz"
    assert main(["execute", str(dust_model), "--pose", "dust_1=0.5,0.3,20deg", "--out", str(run)]) == 0
    assert "executed in" in capsys.readouterr().out
    with np.load(run) as npz:  # it ends where the reproduction for those poses ends
        end = model.reproduce(t, dust.TASK.task_parameters(poses, t, None, meta["reference_yaws"])).mean[-1]
        np.testing.assert_allclose(npz["position"][-1], end, atol=0.05)


def test_a_moved_model_of_an_inferred_task_reproduces_and_executes(planar, tmp_path, capsys):
    model_path, demoset = planar
    task = demoset.task
    x, y, yaw = task.default_poses["end"]
    out = tmp_path / "rep.npz"
    argv = ["reproduce", str(model_path), "--pose", f"end={x + 0.1},{y},{yaw}", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    model, meta = io.load_model(model_path)
    t = np.linspace(*meta["time_range"], 200)
    poses = dict(task.default_poses, end=(x + 0.1, y, yaw))
    frames = task.task_parameters(poses, t, reference_yaws=meta["reference_yaws"])
    with np.load(out) as npz:
        np.testing.assert_allclose(npz["mean"], model.reproduce(t, frames).mean, atol=1e-12)
    assert main(["execute", str(model_path), "--out", str(tmp_path / "run.npz")]) == 0
    assert "executed in" in capsys.readouterr().out


def _strip_task(model_path: Path) -> None:
    """Make ``model_path`` an older file: its sidecar without the task."""
    side_path = model_path.with_suffix(".json")
    side = json.loads(side_path.read_text())
    assert side["meta"].pop("task") is not None
    side_path.write_text(json.dumps(side))


def test_an_older_dust_model_without_its_task_still_reproduces(dust_model, tmp_path):
    _strip_task(dust_model)
    model, meta = io.load_model(dust_model)
    assert "task" not in meta and io.model_task(meta) == dust.TASK  # named by its dataset's meta
    assert main(["reproduce", str(dust_model), "--out", str(tmp_path / "rep.npz")]) == 0


def test_an_older_model_of_an_inferred_task_needs_its_dataset(tmp_path, capsys):
    demoset = DemoSet(two_frame_demos(seed=5), ("start", "end"), ("x", "y"), ("", ""))
    dataset = io.save_dataset(tmp_path / "data" / "planar.npz", demoset)
    model_path = tmp_path / "model.npz"
    assert main(["fit", str(dataset), "-k", str(K), "--out", str(model_path)]) == 0
    _strip_task(model_path)
    assert main(["reproduce", str(model_path), "--out", str(tmp_path / "rep.npz")]) == 0  # its dataset
    shutil.rmtree(dataset.parent)
    capsys.readouterr()
    assert main(["reproduce", str(model_path), "--out", str(tmp_path / "rep.npz")]) == 2
    assert "no demonstration file" in capsys.readouterr().err
