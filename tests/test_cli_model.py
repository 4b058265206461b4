"""``workbench demos | fit | reproduce`` end to end in a temporary directory."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench import io
from workbench.cli import main
from workbench.tasks import dust
from workbench.tasks.planar import with_task


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> Path:
    """A K=6 model of the bundled set, fitted through the CLI."""
    path = tmp_path_factory.mktemp("model") / "model.npz"
    assert main(["fit", "-k", "6", "--out", str(path)]) == 0
    return path


def test_demos_regenerates_the_bundled_set(tmp_path, capsys):
    out = tmp_path / "dust.npz"
    assert main(["demos", "--out", str(out), "--seed", "0", "--n", "6"]) == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "6 demonstrations" in text
    assert "dust_2 hidden 4.02-6.98 s" in text and "3 of 6 demonstrations have an occluded frame" in text
    regenerated, bundled = io.load_dataset(out), io.load_dataset()
    for a, b in zip(regenerated.demos, bundled.demos, strict=True):
        np.testing.assert_allclose(a.data, b.data, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(a.available, b.available)
    assert json.loads((tmp_path / "dust.json").read_text())["meta"] == bundled.meta


def test_demos_options(tmp_path, capsys):
    out = tmp_path / "few.npz"
    assert main(["demos", "--out", str(out), "--n", "3", "--seed", "5", "--occlude", "2:dust_pan=1,2.5"]) == 0
    demoset = io.load_dataset(out)
    t = demoset.demos[2].data[:, 0]
    np.testing.assert_array_equal(~demoset.demos[2].available[:, 1], (t >= 1) & (t <= 2.5))
    assert demoset.demos[0].available.all() and demoset.demos[1].available.all()
    assert main(["demos", "--n", "2", "--no-occlusions"]) == 0
    text = capsys.readouterr().out
    assert "0 of 2 demonstrations have an occluded frame" in text and "not saved" in text
    assert main(["demos", "--show", str(out)]) == 0
    assert "dust_pan hidden 1.01-2.46 s" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["demos", "--occlude", "dust_1=1,2"], "M:FRAME=T0,T1"),
        (["demos", "--occlude", "9:dust_1=1,2"], "demonstration 9 does not exist"),
        (["demos", "--occlude", "0:robot=1,2"], "robot frame is always observed"),
        (["demos", "--occlude", "0:dust_1=1"], "expected 2 comma-separated numbers"),
        (["demos", "--occlude", "0:dust_1=2,1"], "t0 <= t1"),
        (["demos", "--no-occlusions", "--occlude", "0:dust_1=1,2"], "contradict"),
        (["demos", "--n", "0"], "positive integer"),
        (["demos", "--seed", "-1"], "--seed must be a non-negative integer, got -1"),
        (["demos", "--show", "a.npz", "--out", "b.npz"], "give one"),
        (["demos", "--show", "missing.npz"], "missing.npz: file not found"),
        (["fit", "missing.npz"], "missing.npz: file not found"),
        (["fit", "-k", "0"], "n_components (K) must be >= 1, whole number; 0 is out of range"),
        (["fit", "--bic", "5:2"], "1 <= A <= B"),
        (["fit", "--bic", "a:b"], "expected A:B"),
        (["fit", "--reg", "-1"], "reg must be"),
        (["fit", "--out", "model.txt"], "must end in .npz"),
        (["fit", "--time-scale", "0.1"], "pbdlib .mat imports only"),
    ],
)
def test_bad_input_exits_2_with_a_message(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"workbench {argv[0]}: error:" in err and message in err


def test_fit_prints_a_summary_and_saves(model_path, capsys):
    model, meta = io.load_model(model_path)
    assert model.n_components == 6 and model.means_.shape == (4, 6, 5)
    assert meta["frame_names"] == list(dust.FRAME_NAMES) and meta["output_names"] == list(dust.OUTPUT_NAMES)
    assert meta["time_range"] == [0.0, 10.0]
    assert meta["reference_yaws"] == pytest.approx(io.load_dataset().reference_yaws())
    assert main(["fit", "-k", "3", "--e-step", "frames", "--reg", "1e-3"]) == 0
    captured = capsys.readouterr()
    assert "N = 1200 points" in captured.out
    for word in ("K = 3:", "iterations", "converged", "log-likelihood", "BIC", "time"):
        assert word in captured.out
    assert "fitting K = 3" in captured.err


def test_fit_bic_range_marks_the_best(tmp_path, capsys):
    out = tmp_path / "best.npz"
    assert main(["fit", "--bic", "2:4", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    rows = [line.split() for line in captured.out.splitlines() if line.strip()[:1].isdigit()]
    assert [int(r[0]) for r in rows] == [2, 3, 4]
    bics = [float(r[1]) for r in rows]
    best = [r for r in rows if "best" in " ".join(r)]
    assert len(best) == 1 and float(best[0][1]) == min(bics)
    assert "[3/3] K = 4" in captured.err
    model, _ = io.load_model(out)
    assert model.n_components == int(best[0][0])


def test_reproduce_writes_the_outputs(model_path, tmp_path, capsys):
    out = tmp_path / "rep.npz"
    argv = [
        "reproduce",
        str(model_path),
        "--pose",
        "dust_1=0.5,0.3,20deg",
        "--pose",
        "dust_2=0.8,0,-0.2",
        "--hide",
        "dust_2",
        "--window",
        "dust_pan=5,10",
        "--window",
        "dust_1=0,2",
        "--window",
        "dust_1=4,10",
        "--covariance",
        "moment",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "reproduced 200 steps" in text and "peak importance" in text and "wrote" in text
    with np.load(out, allow_pickle=False) as npz:
        arrays = {key: npz[key] for key in npz.files}
    assert {"t", "mean", "covariance", "importance", "precision", "log_precision", "available"} <= set(arrays)
    t = arrays["t"]
    assert arrays["mean"].shape == (200, 4) and arrays["covariance"].shape == (200, 4, 4)
    assert arrays["importance"].shape == (200, 4) and arrays["available"].shape == (200, 4)
    np.testing.assert_array_equal(arrays["available"][:, 3], False)
    np.testing.assert_array_equal(arrays["available"][:, 1], t >= 5)
    dust_1_seen = (t <= 2) | (t >= 4)
    np.testing.assert_array_equal(arrays["available"][:, 2], dust_1_seen)
    np.testing.assert_array_equal(arrays["importance"][:, 3], 0.0)
    np.testing.assert_array_equal(arrays["importance"][t < 5, 1], 0.0)
    np.testing.assert_allclose(arrays["importance"].sum(axis=1), 1.0)
    np.testing.assert_allclose(np.log(arrays["precision"]), arrays["log_precision"])
    # The same as reproducing in Python with the same frames.
    model, meta = io.load_model(model_path)
    poses = dict(dust.default_poses(), dust_1=(0.5, 0.3, np.radians(20)), dust_2=(0.8, 0.0, -0.2))
    task = dust.task_parameters(
        poses, t, {"dust_2": False, "dust_pan": t >= 5, "dust_1": dust_1_seen}, meta["reference_yaws"]
    )
    rep = model.reproduce(t, task, covariance="moment")
    np.testing.assert_allclose(arrays["mean"], rep.mean, atol=1e-12)
    side = json.loads((tmp_path / "rep.json").read_text())
    assert side["format"] == "workbench-reproduction" and side["frame_names"] == list(dust.FRAME_NAMES)
    assert side["hidden"] == ["dust_2"] and side["covariance"] == "moment"
    assert side["poses"]["dust_1"][2] == pytest.approx(np.radians(20))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--pose", "dust_1=1,2"], "expected 3 comma-separated numbers"),
        (["--pose", "dust_1=a,2,3"], "'a' is not a number"),
        (["--pose", "dust_3=1,2,3"], "unknown frame 'dust_3'"),
        (["--pose", "robot=1,2,3"], "robot frame is fixed"),
        (["--hide", "robot"], "robot frame is fixed and always observed"),
        (["--hide", "table"], "unknown frame 'table'"),
        (["--window", "dust_1=5,2"], "T0 must not be after T1"),
        (["--window", "dust_1"], "expected NAME=VALUES"),
        (["--hide", "dust_1", "--window", "dust_1=1,2"], "also hidden"),
        (["--steps", "1"], "--steps must be between 2 and 100000"),
        (["--steps", "100000000"], "--steps must be between 2 and 100000"),
    ],
)
def test_reproduce_bad_input(model_path, tmp_path, capsys, extra, message):
    assert main(["reproduce", str(model_path), *extra, "--out", str(tmp_path / "r.npz")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r.npz").exists()


def test_reproduce_a_training_demonstration(model_path, tmp_path, capsys):
    out = tmp_path / "demo.npz"
    assert main(["reproduce", str(model_path), "--demo", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    line = next(line for line in text.splitlines() if "RMSE to demonstration 3" in line)
    position = float(line.rsplit("position", 1)[1])
    assert 0.0 < position < 0.08
    demo, pose = io.load_dataset().demos[3], io.load_dataset().poses[3]
    with np.load(out) as npz:
        np.testing.assert_array_equal(npz["t"], demo.data[:, 0])
    side = json.loads((tmp_path / "demo.json").read_text())
    assert side["demo"] == 3 and side["poses"]["dust_1"] == pytest.approx(list(pose["dust_1"]))
    saved = tmp_path / "d.npz"
    assert main(["demos", "--n", "2", "--seed", "4", "--out", str(saved)]) == 0
    argv = ["reproduce", str(model_path), "--demo", "1", "--dataset", str(saved), "--out", str(out)]
    assert main(argv) == 0
    side = json.loads((tmp_path / "demo.json").read_text())
    assert side["poses"]["dust_2"] == pytest.approx(list(io.load_dataset(saved).poses[1]["dust_2"]))
    capsys.readouterr()
    assert main(["reproduce", str(model_path), "--demo", "6", "--out", str(out)]) == 2
    assert "demonstrations 0..5" in capsys.readouterr().err
    assert main(["reproduce", str(model_path), "--dataset", str(saved), "--out", str(out)]) == 2
    assert "only used with --demo" in capsys.readouterr().err


def test_reproduce_missing_model_and_bad_out(model_path, tmp_path, capsys):
    assert main(["reproduce", str(tmp_path / "none.npz"), "--out", str(tmp_path / "r.npz")]) == 2
    assert "none.npz: file not found" in capsys.readouterr().err
    assert main(["reproduce", str(model_path), "--out", str(tmp_path / "r.txt")]) == 2
    assert "must end in .npz" in capsys.readouterr().err


def test_pbdlib_fit_and_reproduce_with_task_params(tmp_path, capsys):
    data02, task_params = pbdlib_file("Data02.mat"), pbdlib_file("taskParams.mat")
    model = tmp_path / "pbd.npz"
    argv = ["fit", str(data02), "-k", "3", "--e-step", "frames", "--time-scale", "0.1", "--out", str(model)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    iterations = int(re.search(r"K = 3: (\d+) iterations, converged", out).group(1))
    assert iterations > 6  # pbdlib's rule stops at 6, before the log-likelihood settled
    assert main([*argv, "--stopping", "pbdlib"]) == 0
    captured = capsys.readouterr()
    assert "K = 3: 6 iterations, NOT converged" in captured.out
    assert "pbdlib's rule" in captured.err
    out = tmp_path / "rep.npz"

    def reproduce(*extra: str) -> int:
        return main(["reproduce", str(model), *extra, "--out", str(out)])

    assert reproduce("--task-params", str(task_params), "--situation", "2") == 0
    with np.load(out) as npz:
        assert npz["mean"].shape == (200, 2)
    # The model file carries the task inferred from Data02, so its frames' poses (by default the
    # task's default poses) are enough, as in Python with that task.
    assert reproduce() == 0
    fitted, meta = io.load_model(model)
    task = with_task(io.load_dataset(data02, time_scale=0.1)).task
    t = np.linspace(*meta["time_range"], 200)
    frames = task.task_parameters(task.default_poses, t, reference_yaws=meta["reference_yaws"])
    with np.load(out) as npz:
        np.testing.assert_allclose(npz["mean"], fitted.reproduce(t, frames).mean, atol=1e-12)
    assert reproduce("--task-params", str(task_params), "--situation", "4") == 2  # 4 situations: 0..3


def test_python_dash_m_workbench(tmp_path):
    """The real entry point, in a fresh interpreter: demos -> fit -> reproduce."""
    env = dict(os.environ, PYTHONWARNINGS="error::RuntimeWarning")

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "workbench", *args],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )

    done = run("demos", "--out", "d.npz", "--n", "4", "--seed", "2")
    assert done.returncode == 0, done.stderr
    done = run("fit", "d.npz", "-k", "5", "--out", "m.npz")
    assert done.returncode == 0, done.stderr
    assert "K = 5:" in done.stdout and "fitting" in done.stderr
    done = run("reproduce", "m.npz", "--hide", "dust_1", "--out", "r.npz")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "r.npz").exists() and (tmp_path / "r.json").exists()
    done = run("reproduce", "m.npz", "--hide", "robot", "--out", "r.npz")
    assert done.returncode == 2 and "error:" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.filterwarnings("ignore::workbench.model.ConvergenceWarning")  # --max-iter 6 on purpose
def test_fit_bic_prints_the_iterations_of_a_long_fit(monkeypatch, capsys):
    from workbench.commands import model as model_command
    from workbench.model import TPGMM

    monkeypatch.setattr(model_command, "PROGRESS_AFTER", 0.0)  # every fit counts as long
    assert main(["fit", "--bic", "2:3", "--max-iter", "6"]) == 0
    err = capsys.readouterr().err
    first = TPGMM(n_components=2, max_iter=6, random_state=0).fit(io.load_dataset().demos)
    assert f"  K = 2, iteration 1: log-likelihood {first.log_likelihood_history_[0]:.4f} per point" in err
    assert "[1/2] K = 2: BIC" in err and "[2/2] K = 3: BIC" in err
