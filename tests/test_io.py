"""Saving and loading datasets and models (.npz + .json sidecar), and the pbdlib .mat importers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _pbdlib import pbdlib_file

from workbench import __version__, io
from workbench.model import TPGMM
from workbench.tasks import dust


@pytest.fixture(scope="module")
def demoset():
    return dust.generate_dataset(n=4, seed=3)


@pytest.fixture(scope="module")
def model(demoset):
    return TPGMM(n_components=4, random_state=0).fit(demoset.demos)


# -- datasets ------------------------------------------------------------------------------------


def test_dataset_round_trip(tmp_path, demoset):
    path = io.save_dataset(tmp_path / "set.npz", demoset)
    assert path == tmp_path / "set.npz" and (tmp_path / "set.json").exists()
    loaded = io.load_dataset(path)
    assert loaded.frame_names == demoset.frame_names
    assert loaded.output_names == demoset.output_names and loaded.output_units == demoset.output_units
    assert loaded.meta == json.loads(json.dumps(demoset.meta))
    for a, b in zip(loaded.demos, demoset.demos, strict=True):
        np.testing.assert_array_equal(a.data, b.data)
        np.testing.assert_array_equal(a.A, b.A)
        np.testing.assert_array_equal(a.b, b.b)
        np.testing.assert_array_equal(a.available, b.available)
    assert loaded.poses == demoset.poses
    assert loaded.reference_yaws() == pytest.approx(demoset.reference_yaws())


def test_dataset_sidecar_describes_the_set(tmp_path, demoset):
    io.save_dataset(tmp_path / "set.npz", demoset)
    side = json.loads((tmp_path / "set.json").read_text())
    assert side["format"] == "workbench-dataset" and side["format_version"] == io.FORMAT_VERSION
    assert side["workbench_version"] == __version__
    assert side["frame_names"] == list(dust.FRAME_NAMES)
    assert side["output_names"] == list(dust.OUTPUT_NAMES) and side["output_units"] == ["m", "m", "m", "rad"]
    assert side["n_demos"] == 4 and side["n_steps"] == [200] * 4
    assert side["poses"][0]["dust_1"] == list(demoset.poses[0]["dust_1"])
    assert side["unobserved"][1]["dust_2"][0][0] == pytest.approx(4.02, abs=0.03)
    with np.load(tmp_path / "set.npz", allow_pickle=False) as npz:
        assert set(npz.files) == {"data", "A", "b", "available", "lengths", "frame_names"}


def _circular_mean(yaws, period):
    phase = 2 * np.pi * np.asarray(yaws) / period
    return np.arctan2(np.sin(phase).mean(), np.cos(phase).mean()) * period / (2 * np.pi)


def test_reference_yaws_are_the_circular_mean_training_yaws(demoset):
    reference = demoset.reference_yaws()
    assert set(reference) == set(dust.FRAME_NAMES)
    for name in ("dust_pan", "dust_1", "dust_2"):
        yaws = [p[name][2] for p in demoset.poses]
        assert reference[name] == pytest.approx(_circular_mean(yaws, dust.SYMMETRY_PERIOD[name]))
    assert reference["robot"] == 0.0


def _with_yaws(demoset, name, yaws):
    poses = [
        dict(pose, **{name: (*pose[name][:2], yaw)})
        for pose, yaw in zip(demoset.poses, yaws, strict=True)
    ]
    return io.DemoSet(
        demoset.demos, demoset.frame_names, demoset.output_names, demoset.output_units, poses,
        task=demoset.task,
    )


def test_reference_yaws_straddling_180_degrees_average_to_180_not_0(demoset):
    deg = np.pi / 180
    # the pan (period 2 pi): 179, -179, 178, -178 degrees -> 180 degrees, not the arithmetic 0
    pan = _with_yaws(demoset, "dust_pan", [179 * deg, -179 * deg, 178 * deg, -178 * deg]).reference_yaws()
    assert abs(abs(pan["dust_pan"]) - np.pi) < 1e-9
    # a dust area (period pi): 89 and -89 degrees straddle its wrap at +-90 degrees -> 90 degrees
    dust_1 = _with_yaws(demoset, "dust_1", [89 * deg, -89 * deg, 88 * deg, -88 * deg]).reference_yaws()
    assert abs(abs(dust_1["dust_1"]) - np.pi / 2) < 1e-9
    # ... and 179 and -179 degrees are 1 degree either side of 0 for a dust area (half-turn symmetric)
    dust_2 = _with_yaws(demoset, "dust_2", [179 * deg, -179 * deg, 177 * deg, -177 * deg]).reference_yaws()
    assert dust_2["dust_2"] == pytest.approx(0.0, abs=1e-9)
    # a pan turned to 181 (= -179) or 179 degrees is put on the branch next to the training yaws
    t = np.linspace(0, 10, 5)
    for yaw in (-179 * deg, 179 * deg):
        task = dust.task_parameters(dict(dust.default_poses(), dust_pan=(0.45, -0.38, yaw)), t,
                                    reference_yaws=pan)
        assert abs(task.b[0, 1, 4] - pan["dust_pan"]) == pytest.approx(deg)


def test_bundled_dataset_loads_by_default():
    bundled = io.load_dataset()
    assert bundled.n_demos == 6 and bundled.frame_names == dust.FRAME_NAMES
    assert io.bundled_dataset_path().name == "dust_sweep.npz"


def _write(tmp_path: Path, arrays: dict, sidecar: dict) -> Path:
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    (tmp_path / "bad.json").write_text(json.dumps(sidecar))
    return path


def _saved(tmp_path: Path, demoset) -> tuple[dict, dict]:
    path = io.save_dataset(tmp_path / "good.npz", demoset)
    with np.load(path) as npz:
        arrays = {key: npz[key] for key in npz.files}
    return arrays, json.loads((tmp_path / "good.json").read_text())


def test_load_dataset_errors_name_the_file_and_the_problem(tmp_path, demoset):
    arrays, side = _saved(tmp_path, demoset)
    with pytest.raises(ValueError, match=r"nothere\.npz: file not found"):
        io.load_dataset(tmp_path / "nothere.npz")
    with pytest.raises(ValueError, match=r"must end in \.npz"):
        io.load_dataset(tmp_path / "set.csv")
    path = tmp_path / "lonely.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=r"lonely\.npz: its JSON sidecar lonely\.json is missing"):
        io.load_dataset(path)
    with pytest.raises(ValueError, match=r"bad\.npz: missing array\(s\) \['A'\]"):
        io.load_dataset(_write(tmp_path, {k: v for k, v in arrays.items() if k != "A"}, side))
    with pytest.raises(ValueError, match=r"bad\.npz: array 'b' has shape"):
        io.load_dataset(_write(tmp_path, dict(arrays, b=arrays["b"][:, :, :3]), side))
    with pytest.raises(ValueError, match="'lengths' add up to"):
        io.load_dataset(_write(tmp_path, dict(arrays, lengths=arrays["lengths"][:-1]), side))
    renamed = dict(side, frame_names=["robot", "pan", "d1", "d2"])
    with pytest.raises(ValueError, match="does not belong to this .npz"):
        io.load_dataset(_write(tmp_path, arrays, renamed))
    with pytest.raises(ValueError, match="sidecar says 3 demonstrations"):
        io.load_dataset(_write(tmp_path, arrays, dict(side, n_demos=3)))
    with pytest.raises(ValueError, match="lacks"):
        io.load_dataset(_write(tmp_path, arrays, {k: v for k, v in side.items() if k != "output_units"}))
    with pytest.raises(ValueError, match="format 'workbench-model', expected 'workbench-dataset'"):
        io.load_dataset(_write(tmp_path, arrays, dict(side, format="workbench-model")))
    with pytest.raises(ValueError, match="format version 99"):
        io.load_dataset(_write(tmp_path, arrays, dict(side, format_version=99)))
    with pytest.raises(ValueError, match="non-finite value"):
        data = arrays["data"].copy()
        data[5, 2] = np.nan
        io.load_dataset(_write(tmp_path, dict(arrays, data=data), side))
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        io.load_dataset(tmp_path / "bad.npz")
    path = tmp_path / "pickled.npz"
    np.savez(path, **dict(arrays, frame_names=np.array([object()], dtype=object)))
    (tmp_path / "pickled.json").write_text(json.dumps(side))
    with pytest.raises(ValueError, match="object arrays"):
        io.load_dataset(path)
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file")
    (tmp_path / "garbage.json").write_text(json.dumps(side))
    with pytest.raises(ValueError, match="garbage.npz: not an .npz file"):
        io.load_dataset(tmp_path / "garbage.npz")


def test_save_dataset_rejects_bad_input(tmp_path, demoset):
    with pytest.raises(ValueError, match="must end in .npz"):
        io.save_dataset(tmp_path / "set.json", demoset)
    with pytest.raises(ValueError, match="expected a DemoSet"):
        io.save_dataset(tmp_path / "set.npz", demoset.demos)
    with pytest.raises(ValueError, match="non-finite"):
        bad = io.DemoSet(
            demoset.demos,
            demoset.frame_names,
            demoset.output_names,
            demoset.output_units,
            demoset.poses,
            meta={"x": float("nan")},
        )
        io.save_dataset(tmp_path / "set.npz", bad)


def test_demoset_validation(demoset):
    args = (demoset.demos, demoset.frame_names, demoset.output_names, demoset.output_units)
    with pytest.raises(ValueError, match="4 distinct names"):
        io.DemoSet(demoset.demos, ("a", "b", "c"), *args[2:])
    with pytest.raises(ValueError, match="4 output names"):
        io.DemoSet(demoset.demos, demoset.frame_names, ("x",), ("m",))
    with pytest.raises(ValueError, match="pose dicts"):
        io.DemoSet(*args, poses=demoset.poses[:2])
    with pytest.raises(ValueError, match="no demonstrations"):
        io.DemoSet([], *args[1:])


# -- models --------------------------------------------------------------------------------------


def test_model_round_trip_reproduces_identically(tmp_path, model, demoset):
    meta = {"frame_names": list(dust.FRAME_NAMES), "reference_yaws": demoset.reference_yaws(), "note": "x"}
    path = io.save_model(tmp_path / "model.npz", model, meta)
    loaded, loaded_meta = io.load_model(path)
    assert loaded.get_params() == model.get_params()
    for name in ("priors_", "means_", "covariances_", "log_likelihood_history_"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(model, name))
    for name in ("n_iter_", "converged_", "log_likelihood_", "n_frames_", "n_features_"):
        assert getattr(loaded, name) == getattr(model, name)
    assert loaded_meta["note"] == "x" and loaded_meta["frame_names"] == list(dust.FRAME_NAMES)
    assert loaded_meta["output_names"] == ["x1", "x2", "x3", "x4"]  # not given: generic names
    assert loaded_meta["reference_yaws"] == pytest.approx(demoset.reference_yaws())
    t = np.linspace(0, 10, 120)
    window = (t > 3) & (t < 7)
    task = dust.task_parameters(dust.default_poses(), t, {"dust_2": False, "dust_pan": window})
    for fusion in ("components", "frames"):
        a = model.reproduce(t, task, fusion=fusion, covariance="moment")
        b = loaded.reproduce(t, task, fusion=fusion, covariance="moment")
        for name in ("mean", "covariance", "importance", "log_precision", "weights", "available"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert loaded.score(demoset.demos) == model.score(demoset.demos)


def test_model_sidecar(tmp_path, model):
    io.save_model(tmp_path / "model.npz", model, {"output_names": ["x", "y", "z", "angle"]})
    side = json.loads((tmp_path / "model.json").read_text())
    assert side["format"] == "workbench-model" and side["workbench_version"] == __version__
    assert side["params"] == model.get_params()
    assert side["n_components"] == 4 and side["n_frames"] == 4 and side["dim"] == 5
    assert side["frame_names"] == ["frame_1", "frame_2", "frame_3", "frame_4"]
    assert side["output_names"] == ["x", "y", "z", "angle"]


def test_model_errors(tmp_path, model):
    with pytest.raises(ValueError, match="expected a fitted TPGMM"):
        io.save_model(tmp_path / "m.npz", TPGMM(3))
    with pytest.raises(ValueError, match="meta names do not fit"):
        io.save_model(tmp_path / "m.npz", model, {"frame_names": ["a", "b"]})
    with pytest.raises(ValueError, match="cannot store"):
        io.save_model(tmp_path / "m.npz", model, {"thing": object()})
    path = io.save_model(tmp_path / "m.npz", model)
    with np.load(path) as npz:
        arrays = {key: npz[key] for key in npz.files}
    side = json.loads((tmp_path / "m.json").read_text())

    def write(arrays, side):
        np.savez(tmp_path / "bad.npz", **arrays)
        (tmp_path / "bad.json").write_text(json.dumps(side))
        return tmp_path / "bad.npz"

    with pytest.raises(ValueError, match=r"missing\.npz: file not found"):
        io.load_model(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match=r"missing array\(s\) \['means'\]"):
        io.load_model(write({k: v for k, v in arrays.items() if k != "means"}, side))
    with pytest.raises(ValueError, match="'covariances' has shape"):
        io.load_model(write(dict(arrays, covariances=arrays["covariances"][:, :2]), side))
    with pytest.raises(ValueError, match="n_components=7"):
        io.load_model(write(arrays, dict(side, params=dict(side["params"], n_components=7))))
    with pytest.raises(ValueError, match=r"sidecar .params.: reg must be >= 0; -1 is out of range$"):
        io.load_model(write(arrays, dict(side, params=dict(side["params"], reg=-1))))
    with pytest.raises(ValueError, match="do not fit TPGMM"):
        io.load_model(write(arrays, dict(side, params=dict(side["params"], colour="red"))))
    with pytest.raises(ValueError, match="sum to 1"):
        io.load_model(write(dict(arrays, priors=arrays["priors"] * 2), side))
    with pytest.raises(ValueError, match="positive definite"):
        io.load_model(write(dict(arrays, covariances=-arrays["covariances"]), side))
    with pytest.raises(ValueError, match="does not belong"):
        io.load_model(write(arrays, dict(side, frame_names=["a", "b", "c", "d"])))
    with pytest.raises(ValueError, match="expected 'workbench-model'"):
        io.load_model(write(arrays, dict(side, format="workbench-dataset")))


# -- pbdlib --------------------------------------------------------------------------------------


def test_load_pbdlib_mat_shapes_and_time_scale():
    path = pbdlib_file("Data02.mat")
    demos = io.load_pbdlib_mat(path)
    scaled = io.load_pbdlib_mat(path, time_scale=0.1)
    assert len(demos) == 4
    for demo, small in zip(demos, scaled, strict=True):
        assert demo.data.shape == (200, 3) and demo.A.shape == (200, 2, 3, 3) and demo.b.shape == (200, 2, 3)
        assert demo.available.all()
        np.testing.assert_allclose(small.data[:, 0], 0.1 * demo.data[:, 0])
        np.testing.assert_array_equal(small.data[:, 1:], demo.data[:, 1:])
        np.testing.assert_array_equal(small.A, demo.A)
        assert np.all(np.diff(demo.data[:, 0]) > 0)
    from scipy.io import loadmat

    raw = loadmat(path, squeeze_me=True, struct_as_record=False)["s"]
    np.testing.assert_array_equal(demos[2].data, raw[2].Data0.T)
    np.testing.assert_array_equal(demos[2].A[0, 1], raw[2].p[1].A)
    np.testing.assert_array_equal(demos[2].b[0, 1], raw[2].p[1].b)


def test_load_pbdlib_task_params_shapes():
    path = pbdlib_file("taskParams.mat")
    t = np.linspace(0, 2, 50)
    tasks = io.load_pbdlib_task_params(path, t)  # unscaled time: 0..2 as in the file
    assert len(tasks) == 4
    for task in tasks:
        assert task.A.shape == (50, 2, 3, 3) and task.b.shape == (50, 2, 3) and task.available.all()
    assert io.load_pbdlib_task_params(path, 7)[0].n_steps == 7
    demos = io.load_pbdlib_mat(pbdlib_file("Data02.mat"))  # trained on the same unscaled time
    model = TPGMM(3, e_step="frames").fit(demos)
    rep = model.reproduce(t, tasks[1])
    assert rep.mean.shape == (50, 2) and np.all(np.isfinite(rep.mean))


def test_load_dataset_imports_mat_as_a_demoset():
    demoset = io.load_dataset(pbdlib_file("Data02.mat"), time_scale=0.1)
    assert demoset.n_demos == 4 and demoset.frame_names == ("frame_1", "frame_2")
    assert demoset.output_names == ("x1", "x2") and demoset.meta["time_scale"] == 0.1


def test_pbdlib_errors(tmp_path):
    with pytest.raises(ValueError, match=r"nope\.mat: file not found"):
        io.load_pbdlib_mat(tmp_path / "nope.mat")
    with pytest.raises(ValueError, match="time_scale must be a positive"):
        io.load_pbdlib_mat(tmp_path / "nope.mat", time_scale=0)
    (tmp_path / "junk.mat").write_bytes(b"junk" * 40)
    with pytest.raises(ValueError, match="junk.mat"):
        io.load_pbdlib_mat(tmp_path / "junk.mat")
    with pytest.raises(ValueError, match=r"no variable 's' \(found \['taskParams'\]\)"):
        io.load_pbdlib_mat(pbdlib_file("taskParams.mat"))
    with pytest.raises(ValueError, match="no variable 'taskParams'"):
        io.load_pbdlib_task_params(pbdlib_file("Data02.mat"), 10)


def test_missing_pbdlib_data_fails_in_ci_and_skips_elsewhere(monkeypatch):
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="missing in CI"):
        pbdlib_file("no_such_file.mat")
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="not found"):
        pbdlib_file("no_such_file.mat")


def _write_mat(path: Path, data0: list, frames: list[list[tuple]], variable: str = "s") -> Path:
    """A small pbdlib-layout .mat written by scipy: ``variable(n).Data0``, ``.p(j).A``, ``.p(j).b``."""
    from scipy.io import savemat

    items = np.zeros((len(frames),), dtype=[("Data0", "O"), ("p", "O")])
    for n, demo_frames in enumerate(frames):
        p = np.zeros((len(demo_frames),), dtype=[("A", "O"), ("b", "O")])
        for j, (A, b) in enumerate(demo_frames):
            p[j]["A"], p[j]["b"] = A, b
        items[n]["Data0"], items[n]["p"] = data0[n], p
    savemat(path, {variable: items})
    return path


def test_pbdlib_text_fields_name_the_file_and_the_field(tmp_path):
    rng = np.random.default_rng(0)
    data = [np.vstack([np.linspace(0, 1, 20), rng.normal(size=(2, 20))]) for _ in range(2)]
    frame = (np.eye(3), np.zeros(3))
    good = _write_mat(tmp_path / "good.mat", data, [[frame, frame], [frame, frame]])
    assert [demo.data.shape for demo in io.load_pbdlib_mat(good)] == [(20, 3), (20, 3)]
    bad_data = _write_mat(tmp_path / "data.mat", [data[0], "not numbers"], [[frame, frame]] * 2)
    with pytest.raises(ValueError, match=r"data\.mat: field s\(2\)\.Data0 must hold numbers"):
        io.load_pbdlib_mat(bad_data)
    bad_a = _write_mat(tmp_path / "a.mat", data, [[frame, frame], [("eye(3)", np.zeros(3)), frame]])
    with pytest.raises(ValueError, match=r"a\.mat: field s\(2\)\.p\(1\)\.A must hold numbers"):
        io.load_pbdlib_mat(bad_a)
    bad_b = _write_mat(tmp_path / "b.mat", data, [[frame, (np.eye(3), "zero")], [frame, frame]])
    with pytest.raises(ValueError, match=r"b\.mat: field s\(1\)\.p\(2\)\.b must hold numbers"):
        io.load_pbdlib_mat(bad_b)
    bad_task = _write_mat(tmp_path / "task.mat", data, [[frame, ("I", np.zeros(3))]], "taskParams")
    with pytest.raises(ValueError, match=r"task\.mat: field taskParams\(1\)\.p\(2\)\.A must hold"):
        io.load_pbdlib_task_params(bad_task, 10)


def test_model_round_trip_keeps_what_the_model_knows_about_its_evidence(tmp_path):
    # frame 1 seen only while t < 0.2: low evidence later, and time outside [0, 1] is extrapolation
    from _two_frames import start_frame_seen_until, two_frame_demos

    demos = start_frame_seen_until(two_frame_demos(seed=3), 0.2)
    model = TPGMM(n_components=4).fit(demos)
    assert model.evidence_share_.min() < 0.5  # the case where the saved evidence matters
    loaded, _ = io.load_model(io.save_model(tmp_path / "m.npz", model))
    for name in ("frame_evidence_", "evidence_share_", "data_min_", "data_max_", "reg_diagonal_"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(model, name))
    assert loaded.min_evidence_ == model.min_evidence_
    assert loaded.n_live_components_ == model.n_live_components_
    t = np.linspace(-0.5, 1.5, 60)
    task = demos[0].task  # reproduction over the first demonstration's frames, beyond the data range
    task = type(task)(task.A[0], task.b[0], n_steps=len(t))
    with pytest.warns(UserWarning):
        expected = model.reproduce(t, task)
    with pytest.warns(UserWarning):
        got = loaded.reproduce(t, task)
    np.testing.assert_array_equal(got.mean, expected.mean)
    np.testing.assert_array_equal(got.importance, expected.importance)
    np.testing.assert_array_equal(got.log_precision, expected.log_precision)
