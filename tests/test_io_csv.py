"""Your own trajectories from CSV files: every value against the generator that wrote the files
(``tests/_two_frames.py``) or a hand-computed rotation; errors name the file, line and column."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
from _two_frames import two_frame_demos
from scipy.spatial.transform import Rotation

from workbench import io
from workbench.cli import main
from workbench.model import TPGMM, Demonstration
from workbench.session import Session

HIDDEN = slice(20, 41)
"""The rows where the end frame is not seen in the CSV files."""


def _yaw(A: np.ndarray) -> float:
    return float(np.arctan2(A[2, 1], A[1, 1]))


def _write_planar(folder: Path, demos: list[Demonstration]) -> list[Path]:
    paths = []
    for m, demo in enumerate(demos):
        path = folder / f"demo_{m}.csv"
        with open(path, "w", newline="") as handle:
            out = csv.writer(handle)
            out.writerow(["t", "x", "y", "start_x", "start_y", "start_yaw", "end_x", "end_y", "end_yaw"])
            for n, row in enumerate(demo.data):
                cells = [*row]
                for j in range(2):
                    A, b = demo.A[n, j], demo.b[n, j]
                    pose = [b[1], b[2], _yaw(A)]
                    cells += [""] * 3 if (j == 1 and HIDDEN.start <= n < HIDDEN.stop) else pose
                out.writerow([repr(float(c)) if c != "" else "" for c in cells])
        paths.append(path)
    return paths


@pytest.fixture(scope="module")
def truth() -> list[Demonstration]:
    return two_frame_demos(seed=4, n_demos=4, n_steps=60)


def test_planar_files_give_the_generators_frames_data_and_gaps(tmp_path, truth):
    demoset = io.import_csv(_write_planar(tmp_path, truth))
    assert demoset.frame_names == ("start", "end") and demoset.output_names == ("x", "y")
    for demo, true in zip(demoset.demos, truth, strict=True):
        np.testing.assert_array_equal(demo.data, true.data)
        expected = np.ones((60, 2), dtype=bool)
        expected[HIDDEN, 1] = False
        np.testing.assert_array_equal(demo.available, expected)
        seen = demo.available
        np.testing.assert_allclose(demo.A[seen], true.A[seen], atol=1e-12)
        np.testing.assert_allclose(demo.b[seen], true.b[seen], atol=1e-12)
    first = truth[0]
    assert demoset.poses[0]["end"] == pytest.approx((first.b[0, 1, 1], first.b[0, 1, 2], _yaw(first.A[0, 1])))


def test_a_model_of_the_imported_set_is_the_model_of_the_generators_set(tmp_path, truth):
    demoset = io.import_csv(_write_planar(tmp_path, truth))
    hidden = [Demonstration(m.data, m.A, m.b, i.available) for m, i in zip(truth, demoset.demos, strict=True)]
    imported = TPGMM(n_components=3, random_state=0).fit(demoset.demos)
    expected = TPGMM(n_components=3, random_state=0).fit(hidden)  # what is not seen is ignored
    np.testing.assert_allclose(imported.priors_, expected.priors_, atol=1e-12)
    np.testing.assert_allclose(imported.means_, expected.means_, atol=1e-10)


def test_a_3d_frame_reads_a_scalar_first_quaternion(tmp_path):
    t = np.linspace(0.0, 1.0, 5)
    rows = [["t", "x", "y", "z", "cup_x", "cup_y", "cup_z", "cup_qw", "cup_qx", "cup_qy", "cup_qz",
             "base_x", "base_y", "base_yaw"]]  # the base is seen at every step
    half = np.sqrt(0.5)  # a quarter turn about z: (cos 45 deg, 0, 0, sin 45 deg)
    for n, tn in enumerate(t):
        pose = ["", "", "", "", "", "", ""] if n == 2 else [0.1, 0.2, 0.3 + tn, half, 0, 0, half]
        rows.append([tn, tn, 2 * tn, 0.5, *pose, 0.0, 0.0, 0.0])
    path = tmp_path / "one.csv"
    with open(path, "w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    (demo,) = io.import_csv([path]).demos
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # by hand
    np.testing.assert_allclose(demo.A[0, 0, 1:, 1:], quarter, atol=1e-15)
    np.testing.assert_allclose(demo.b[4, 0], [0.0, 0.1, 0.2, 1.3])
    assert demo.available[:, 0].tolist() == [True, True, False, True, True]
    random = Rotation.random(random_state=7)
    x, y, z, w = random.as_quat()
    rows[1][4:11] = [0.0, 0.0, 0.0, w, x, y, z]
    with open(path, "w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    np.testing.assert_allclose(io.import_csv([path]).demos[0].A[0, 0, 1:, 1:], random.as_matrix(), atol=1e-12)


def _one(tmp_path: Path, lines: list[str], name: str = "bad.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        (["x,t,f_x,f_y,f_yaw", "0,0,0,0,0", "1,1,0,0,0"], "the first column must be 't'"),
        (["t,x,y", "0,0,0", "1,1,1"], "no frame columns"),
        (["t,x,y,f_x,f_y,f_yaw", "0,0,0,1,,0", "1,1,1,1,1,0"], "line 2: frame 'f' is only partly given"),
        (["t,x,y,f_x,f_y,f_yaw", "0,0,0,1,1,0", "0,1,1,1,1,0"], "line 3: t must increase"),
        (["t,x,y,f_x,f_y,f_yaw", "0,0,0,1,1,0", "1,one,1,1,1,0"],
         "line 3, column 'x': 'one' is not a number"),
        (["t,x,y,f_x,f_y,f_yaw", "0,0,0,1,1,0", "1,,1,1,1,0"], "line 3: t and every output need a number"),
        (["t,x,f_x,f_y,f_yaw", "0,0,1,1,0", "1,1,1,1,0"], "move the first 2 outputs, but only ['x']"),
        (["t,x,y,f_x,f_y,f_yaw", "0,0,0,1,1,0"], "needs a header line and at least two rows"),
    ],
)
def test_bad_files_say_what_and_where(tmp_path, lines, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        io.import_csv([_one(tmp_path, lines)])


def test_files_must_agree_and_be_regular(tmp_path):
    a = _one(tmp_path, ["t,x,y,f_x,f_y,f_yaw", "0,0,0,1,1,0", "1,1,1,1,1,0"], "a.csv")
    b = _one(tmp_path, ["t,y,x,f_x,f_y,f_yaw", "0,0,0,1,1,0", "1,1,1,1,1,0"], "b.csv")
    with pytest.raises(ValueError, match="b.csv: its columns"):
        io.import_csv([a, b])
    device = tmp_path / "zero.csv"
    device.symlink_to("/dev/zero")
    with pytest.raises(ValueError, match="is a device, not a regular file"):
        io.import_csv([device])


def test_the_cli_imports_csv_files_into_a_set_the_workbench_serves(tmp_path, truth, capsys):
    paths = _write_planar(tmp_path, truth)
    out = tmp_path / "mine.npz"
    assert main(["import", *map(str, paths), "-o", str(out)]) == 0
    assert "4 demonstrations (60-60 steps), outputs x, y, frames start, end" in capsys.readouterr().out
    session = Session(dataset=out, n_components=3)
    assert session.frame_names == ("start", "end")
    assert session.poses["end"] == pytest.approx(
        (truth[0].b[0, 1, 1], truth[0].b[0, 1, 2], _yaw(truth[0].A[0, 1])), abs=1e-9)
    assert main(["import", str(paths[0]), "--tool", "tool", "-o", str(tmp_path / "x.npz")]) == 2
    assert "CSV files are read as they are" in capsys.readouterr().err


def test_the_readmes_numpy_recipe_writes_a_set_the_workbench_opens(tmp_path, monkeypatch):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    recipe = readme.split("<!-- recipe: own-arrays -->\n```python\n", 1)[1].split("```", 1)[0]
    assert len(recipe.strip().splitlines()) <= 15
    monkeypatch.chdir(tmp_path)
    exec(compile(recipe, "README recipe", "exec"), {})
    session = Session(dataset=tmp_path / "mine.npz", n_components=2)
    assert session.frame_names == ("goal",) and len(session.demonstrations) == 3
    assert session.poses["goal"][:2] == pytest.approx((1.0, 0.0))
