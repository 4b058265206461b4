"""``workbench import`` and ``workbench demos --task pick-place-3d`` on real bags."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main
from workbench.io import load_dataset
from workbench.tasks import pick_place as pp

ROOT = Path(__file__).resolve().parents[1]
SEED = 4


@pytest.fixture(scope="module")
def bag_dir(tmp_path_factory):
    """Two demonstrations recorded by the CLI as ROS 1 bags (seed ``SEED``, the bundled noise)."""
    folder = tmp_path_factory.mktemp("cli") / "bags"
    assert main(["demos", "--task", "pick-place-3d", "--n", "2", "--seed", str(SEED),
                 "--bag-format", "ros1", "-o", str(folder)]) == 0
    return folder


def _import(bags, out, *extra):
    return main(["import", *map(str, bags), "--tool", "tool", "--frames", "base", "cup", "box",
                 "-o", str(out), *extra])


def _one_line_error(capsys, text):
    err = capsys.readouterr().err
    assert err.startswith("workbench ") and err.count("\n") == 1 and text in err, err
    return err


def test_demos_records_bags_that_import_to_the_ground_truth(bag_dir, tmp_path, capsys):
    bags = sorted(bag_dir.iterdir())
    assert [p.name for p in bags] == ["pick_place_00.bag", "pick_place_01.bag"]
    out = tmp_path / "pick.npz"
    assert _import(bags, out) == 0
    assert "wrote" in capsys.readouterr().out and out.with_suffix(".json").exists()
    ds = load_dataset(out)
    truth = pp.generate(2, SEED, noise=pp.DEFAULT_NOISE)
    for demo, pose, rec in zip(ds.demos, ds.poses, truth, strict=True):
        np.testing.assert_allclose(demo.data[:, 1:], rec.tool_positions, atol=1e-9)
        for name in ("cup", "box"):  # the tracked poses carry the bundled 0.5 mm noise
            np.testing.assert_allclose(pose[name][:3], rec.scene.pose(name)[0], atol=3e-3)
        assert not demo.available[:, 1].all() and demo.available[:, [0, 2]].all()
    assert main(["demos", "--show", str(out)]) == 0  # 3D poses are listed as positions
    text = capsys.readouterr().out
    assert "demo 0: base (0.000, 0.000, 0.050)" in text and "cup hidden" in text
    shown = re.search(r"demo 0: .*cup \((-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\)", text).groups()
    np.testing.assert_allclose(np.array(shown, dtype=float), truth[0].scene.cup_position, atol=3e-3)


def test_an_existing_output_needs_force(bag_dir, tmp_path, capsys):
    bags = sorted(bag_dir.iterdir())
    out = tmp_path / "pick.npz"
    out.write_bytes(b"keep me")
    assert _import(bags, out) == 2
    _one_line_error(capsys, "pick.npz exists; pass --force to overwrite it")
    assert out.read_bytes() == b"keep me" and not out.with_suffix(".json").exists()
    out.with_suffix(".json").write_text("{}")
    out.unlink()
    assert _import(bags, out) == 2  # the sidecar alone also counts
    _one_line_error(capsys, "pick.json exists")
    assert _import(bags, out, "--force", "--rate", "20") == 0
    assert load_dataset(out).demos[0].data[1, 0] == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"tool": "gripper"}, "tool 'gripper' is not in the transform tree; frames present: base, box"),
        ({"frames": ["cup", "mug"]}, "frame 'mug' is never seen in any bag"),
        ({"bag": "junk.bag"}, "cannot be read as a ROS 1 .bag file"),
        ({"out": "pick.txt"}, "the file name must end in .npz"),
        ({"rate": "-3"}, "rate must be a positive number of Hz"),
    ],
)
def test_errors_exit_2_with_one_line_and_write_nothing(bag_dir, tmp_path, capsys, change, message):
    bags = sorted(bag_dir.iterdir())
    if "bag" in change:
        junk = tmp_path / change["bag"]
        junk.write_bytes(b"\x00not a bag" * 100)
        bags = [*bags, junk]
    out = tmp_path / change.get("out", "pick.npz")
    frames = change.get("frames", ["base", "cup", "box"])
    tool = change.get("tool", "tool")
    argv = ["import", *map(str, bags), "--tool", tool, "--frames", *frames, "-o", str(out)]
    if "rate" in change:
        argv += ["--rate", change["rate"]]
    assert main(argv) == 2
    _one_line_error(capsys, message)
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_a_broken_tree_from_the_command_line(tmp_path, capsys):
    from workbench.io.bag_writing import write_tf_bag

    rec = pp.generate(1, seed=2)[0]
    path = write_tf_bag(tmp_path / "no_camera", [s for s in rec.streams if s.child != "camera"])
    assert _import([path], tmp_path / "pick.npz") == 2
    _one_line_error(capsys, "broken transform tree: 'cup' (through camera -> cup) does not connect to")


def test_the_installed_command_exits_2_without_a_traceback(tmp_path):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + b"\xff" * 64)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-m", "workbench", "import", str(junk), "--tool", "tool", "--frames", "cup",
         "-o", str(tmp_path / "out.npz")],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert "cannot be read" in result.stderr and not (tmp_path / "out.npz").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--occlude", "0:cup=1,2"], "--occlude is for the dust task"),
        (["--no-occlusions"], "--no-occlusions is for the dust task"),
        ([], "give --out DIR"),
    ],
)
def test_pick_place_demos_refuse_dust_options(tmp_path, capsys, extra, message):
    out = [] if not extra else ["-o", str(tmp_path / "bags")]
    assert main(["demos", "--task", "pick-place-3d", *extra, *out]) == 2
    _one_line_error(capsys, message)
    assert not (tmp_path / "bags").exists()


def test_pick_place_demos_refuse_to_overwrite_bags(bag_dir, capsys):
    argv = ["demos", "--task", "pick-place-3d", "--n", "2", "--bag-format", "ros1", "-o", str(bag_dir)]
    assert main(argv) == 2
    _one_line_error(capsys, "pick_place_00.bag, pick_place_01.bag exist already")


def test_the_parser_lists_the_writer_formats():
    from workbench.commands.importing import BAG_FORMATS
    from workbench.io.bag_writing import BAG_FORMATS as WRITER_FORMATS

    assert BAG_FORMATS == WRITER_FORMATS
