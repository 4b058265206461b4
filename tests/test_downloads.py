"""Downloads from the browser (#29): the reproduction as CSV, the training set as a zip of its
.npz + .json; the content checked against the Session, the transfer over a real websocket."""

from __future__ import annotations

import io
import zipfile

import numpy as np
from test_server import Connection, running_app

from workbench.io.exports import dataset_zip, reproduction_csv
from workbench.session import Session


def test_the_reproduction_csv_holds_the_reproduction():
    s = Session()
    s.set_observed("dust_1", False)
    rep = s.reproduction
    text = reproduction_csv(rep, s.task.output_names, s.frame_names)
    header = text.splitlines()[0].split(",")
    table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)
    assert table.shape == (len(rep.t), len(header))
    column = {name: table[:, k] for k, name in enumerate(header)}
    np.testing.assert_allclose(column["t"], rep.t, rtol=1e-9)
    for i, name in enumerate(s.task.output_names):
        np.testing.assert_allclose(column[name], rep.mean[:, i], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(column[f"{name}_sd"] ** 2, rep.covariance[:, i, i], rtol=1e-8)
    np.testing.assert_allclose(column["log10_precision"], s.log10_precision, rtol=1e-9)
    np.testing.assert_array_equal(column["importance_dust_1"], 0.0)  # not seen: no say
    total = sum(column[f"importance_{n}"] for n in s.frame_names)
    np.testing.assert_allclose(total, 1.0, atol=1e-9)


def test_the_dataset_zip_unpacks_to_a_set_the_workbench_opens(tmp_path):
    s = Session()
    archive = zipfile.ZipFile(io.BytesIO(dataset_zip(s.demoset, "mine")))
    assert sorted(archive.namelist()) == ["mine.json", "mine.npz"]
    archive.extractall(tmp_path)
    again = Session(dataset=tmp_path / "mine.npz")
    assert again.demoset.n_demos == s.demoset.n_demos
    np.testing.assert_array_equal(again.demoset.demos[0].data, s.demoset.demos[0].data)


def test_the_buttons_send_the_files_to_the_browser():
    with running_app() as app:
        conn = Connection(app)
        name = conn.view.plots.download(conn.view)
        conn.view.teach.download_button.value = True  # click
        assert conn.client.wait_for(lambda: len(conn.client.messages("FileTransferStartDownload")) == 2)
        starts = conn.client.messages("FileTransferStartDownload")
        csv = reproduction_csv(conn.session.reproduction, conn.session.task.output_names,
                               conn.session.frame_names).encode()
        assert starts[0]["filename"] == name and starts[0]["size_bytes"] == len(csv)
        assert starts[0]["mime_type"] == "text/csv"
        assert starts[1]["filename"].startswith("dataset-") and starts[1]["filename"].endswith(".zip")
        assert conn.client.wait_for(lambda: len(conn.client.messages("FileTransferPart")) >= 2)
        conn.close()
