"""``workbench execute`` end to end: a model fitted by the CLI, a run written and read back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.session import Session


@pytest.fixture(scope="module")
def model_path(tmp_path_factory) -> Path:
    """A model of the bundled set with the Session's default settings, fitted through the CLI."""
    session = Session()
    path = tmp_path_factory.mktemp("model") / "model.npz"
    assert main(["fit", "-k", str(session.settings["n_components"]), "--out", str(path)]) == 0
    return path


def test_execute_writes_the_run_and_prints_its_waits(model_path: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run.npz"
    assert main(["execute", str(model_path), "--occlude", "dust_1=1,6", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    # the Session (its own fit of the same data and settings, its own threshold) runs the same
    expected = Session().execute({"dust_1": [(1.0, 6.0)]})
    (frame, (w0, w1)), = expected.waits
    assert f"executed in {expected.duration:.2f} s of wall time" in text and "completed" in text
    assert f"waited for {frame} from {w0:.2f} to {w1:.2f} s" in text
    with np.load(out) as arrays:
        for name, value in expected.arrays().items():
            np.testing.assert_allclose(arrays[name], value, atol=1e-9, err_msg=name)
    sidecar = json.loads(out.with_suffix(".json").read_text())
    assert sidecar["format"] == "workbench-execution" and sidecar["completed"] is True
    assert sidecar["occlusions"] == {"dust_1": [[1.0, 6.0]]}
    assert sidecar["waits"] == [{"frame": frame, "from": w0, "to": w1}]
    assert sidecar["threshold"] == expected.threshold and sidecar["dt"] == 0.05


def test_the_controller_is_chosen_and_written_with_the_run(model_path: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "spring.npz"
    assert main(["execute", str(model_path), "--controller", "spring_damper", "--out", str(out)]) == 0
    expected = Session().execute(controller="spring_damper")
    with np.load(out) as arrays:
        for name, value in expected.arrays().items():
            np.testing.assert_allclose(arrays[name], value, atol=1e-9, err_msg=name)
    sidecar = json.loads(out.with_suffix(".json").read_text())
    assert sidecar["controller"] == "spring_damper" and sidecar["control_cost"] == 0.01
    lqr = tmp_path / "lqr.npz"
    assert main(["execute", str(model_path), "--control-cost", "1", "--out", str(lqr)]) == 0
    sidecar = json.loads(lqr.with_suffix(".json").read_text())
    assert sidecar["controller"] == "lqr" and sidecar["control_cost"] == 1.0
    stiff = Session().execute(control_cost=1.0)
    with np.load(lqr) as arrays:
        np.testing.assert_allclose(arrays["position"], stiff.position, atol=1e-9)


def test_an_occlusion_that_never_ends(model_path: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "forever.npz"
    argv = ["execute", str(model_path), "--occlude", "dust_1=1,inf", "--max-duration", "8", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "executed in 8.00 s" in text and "stopped unfinished" in text and "to 8.00 s" in text
    sidecar = json.loads(out.with_suffix(".json").read_text())
    assert sidecar["occlusions"] == {"dust_1": [[1.0, None]]} and sidecar["completed"] is False


def test_poses_and_hidden_frames_change_the_run(model_path: Path, tmp_path: Path, capsys) -> None:
    session = Session()
    # dust_1 is hidden: without it the converged default fit is below the threshold (without
    # dust_2 it is not, since the fit no longer stops at iteration 37 on a drop)
    session.move_frame("dust_2", x=0.75, y=-0.1, yaw=math.radians(20))
    session.set_observed("dust_1", False)
    expected = session.execute(max_duration=12.0)
    out = tmp_path / "moved.npz"
    argv = ["execute", str(model_path), "--pose", "dust_2=0.75,-0.1,20deg", "--hide", "dust_1",
            "--max-duration", "12", "--out", str(out)]
    assert main(argv) == 0
    assert "waited for dust_1" in capsys.readouterr().out
    with np.load(out) as arrays:
        np.testing.assert_allclose(arrays["position"], expected.position, atol=1e-9)
        np.testing.assert_array_equal(arrays["waiting"], expected.waiting)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--occlude", "dust_9=1,2"], "unknown frame 'dust_9'"),
        (["--occlude", "robot=1,2"], "fixed and always observed"),
        (["--occlude", "dust_1=6,1"], "W0 must not be after W1"),
        (["--occlude", "dust_1=1"], "expected 2 comma-separated numbers"),
        (["--dt", "0"], "dt must be a finite positive number"),
        (["--dt", "nan"], "dt must be a finite positive number"),
        (["--max-duration", "-1"], "max_duration must be a finite positive number"),
        (["--pose", "dust_1=9,9,0"], "outside the workspace"),
        (["--pose", "robot=0,0,1"], "fixed"),
        (["--hide", "dust_7"], "unknown frame 'dust_7'"),
        (["--control-cost", "0"], "control_cost must be a finite positive number"),
    ],
)
def test_bad_arguments_exit_2_with_the_reason(model_path: Path, tmp_path: Path, capsys, extra, message):
    out = tmp_path / "bad.npz"
    assert main(["execute", str(model_path), *extra, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_out_must_be_an_npz(model_path: Path, tmp_path: Path, capsys) -> None:
    assert main(["execute", str(model_path), "--out", str(tmp_path / "run.txt")]) == 2
    assert "must end in .npz" in capsys.readouterr().err
