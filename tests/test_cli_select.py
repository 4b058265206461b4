"""``workbench select`` end to end: the table, its JSON, the executors, the refusals."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench import io
from workbench.cli import main
from workbench.cluster import BLAS_THREAD_VARIABLES
from workbench.model import Demonstration, cross_validate
from workbench.tasks.demoset import DemoSet

REPO = Path(__file__).resolve().parents[1]
KEYS = {"n_components", "heldout_loglik", "heldout_loglik_sd", "rmse", "bic"}


def run_select(argv, capsys) -> tuple[int, str, str]:
    code = main(["select", *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_the_table_and_its_json(tmp_path, capsys):
    out = tmp_path / "table.json"
    code, text, err = run_select(["--k", "2:4", "--cv", "3", "--json", str(out)], capsys)
    assert code == 0
    shape = json.loads(out.read_text())
    expected = cross_validate(io.load_dataset().demos, [2, 3, 4], folds=3, seed=0)
    assert [r["n_components"] for r in shape["results"]] == [2, 3, 4]
    for row, want in zip(shape["results"], expected.rows, strict=True):
        assert set(row) >= KEYS
        assert row["heldout_loglik"] == want.heldout_loglik and row["rmse"] == want.rmse
        assert row["heldout_loglik_sd"] == want.heldout_loglik_sd and row["bic"] == want.bic
    assert shape["best"] == expected.best_k and shape["executor"] == "local"
    assert sorted(m for fold in shape["folds"] for m in fold) == list(range(6))
    assert f"best K = {expected.best_k} " in text and "<- best" in text
    assert text.strip().splitlines()[-1] == f"wrote {out}"
    assert "12/12 fits" in err  # the progress bar's last line (3 K x (3 folds + all data))


def test_processes_give_the_same_json_as_local(tmp_path, capsys):
    local, pooled = tmp_path / "local.json", tmp_path / "pooled.json"
    before = {name: os.environ.get(name) for name in BLAS_THREAD_VARIABLES}
    assert run_select(["--k", "2:3", "--cv", "2", "--json", str(local)], capsys)[0] == 0
    argv = ["--k", "2:3", "--cv", "2", "--executor", "processes:2", "--json", str(pooled)]
    code, text, _ = run_select(argv, capsys)
    assert code == 0
    a, b = json.loads(local.read_text()), json.loads(pooled.read_text())
    assert a["results"] == b["results"] and a["best"] == b["best"]
    assert b["executor"] == "processes:2" and f"{os.getpid()}" not in " ".join(b["workers"])
    # the workers' one BLAS thread is set for them only: this process's environment is as before
    assert {name: os.environ.get(name) for name in BLAS_THREAD_VARIABLES} == before


def test_a_dask_scheduler_gives_the_same_json_and_runs_the_fits_on_its_workers(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    local, remote = tmp_path / "local.json", tmp_path / "dask.json"
    assert run_select(["--k", "2:3", "--cv", "2", "--json", str(local)], capsys)[0] == 0
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster, distributed.Client(cluster) as client:
        pids = {str(pid) for pid in client.run(os.getpid).values()}
        spec = "dask://" + cluster.scheduler_address.removeprefix("tcp://")
        argv = ["--k", "2:3", "--cv", "2", "--executor", spec, "--json", str(remote)]
        code, text, err = run_select(argv, capsys)
    assert code == 0
    a, b = json.loads(local.read_text()), json.loads(remote.read_text())
    assert a["results"] == b["results"] and b["executor"] == spec
    # LocalCluster's workers have dask's malloc settings: the command says how to start faster ones
    assert "workbench: note: the Dask workers run with glibc's malloc" in err
    assert ("MALLOC_TRIM_THRESHOLD_=134217728 MALLOC_MMAP_THRESHOLD_=33554432 "
            "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False") in err
    assert "MONITOR_INTERVAL=5s dask worker" in err
    assert {w.rsplit(":", 1)[1] for w in b["workers"]} <= pids


def tiny_dataset(path: Path) -> Path:
    """3 demonstrations of 4 points each (distinct time stamps), one fixed frame."""
    demos = []
    for m in range(3):
        t = np.linspace(0.0, 1.0, 4) + 0.01 * m
        data = np.column_stack([t, np.sin(t), np.cos(t)])
        demos.append(Demonstration(data, np.eye(3)[None], np.zeros((1, 3))))
    return io.save_dataset(path, DemoSet(demos, ("robot",), ("x", "y"), ("m", "m")))


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.mark.parametrize("argv, message", [
    (["--k", "0:3"], "--k 0:3: need 1 <= A <= B"),
    (["--k", "5:2"], "need 1 <= A <= B"),
    (["--k", "two"], "expected A:B with whole numbers"),
    (["--cv", "7"], "--cv 7: the dataset has 6 demonstrations, so 2 to 6 folds"),
    (["--cv", "1"], "2 to 6 folds"),
    (["--cv", "half"], "expected loo or a number of folds"),
    (["--reg", "1e-4,x"], "--reg: expected numbers"),
    (["--reg", "-1"], "reg must be finite numbers >= 0"),
    (["--executor", "threads"], "give local, processes[:N] or dask://HOST:PORT"),
    (["--executor", "processes:0"], "N must be between 1 and 256"),
    (["--executor", "dask://127.0.0.1"], "expected dask://HOST:PORT"),
    (["--json", "/no/such/folder/t.json"], "the folder /no/such/folder does not exist"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    code, _, err = run_select(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("workbench select: error: ") and message in lines[0]


def test_more_components_than_points_is_refused(tmp_path, capsys):
    path = tiny_dataset(tmp_path / "tiny.npz")
    code, _, err = run_select([str(path), "--k", "2:9"], capsys)
    assert code == 2
    assert "K = 9 cannot be fitted on the training set of fold 0" in err
    assert "more than the 8 data points" in err and "Traceback" not in err


def test_an_unreachable_scheduler_says_how_to_start_one(capsys):
    pytest.importorskip("distributed")
    port = free_port()
    code, _, err = run_select(["--executor", f"dask://127.0.0.1:{port}", "--timeout", "0.5"], capsys)
    assert code == 2
    assert f"no Dask scheduler answers at tcp://127.0.0.1:{port}" in err
    assert f"dask scheduler --host 127.0.0.1 --port {port}" in err
    assert f"dask worker tcp://127.0.0.1:{port} --nworkers 2 --nthreads 1" in err


def test_without_distributed_dask_says_what_to_install():
    # a real interpreter in which `import distributed` fails, as without the [cluster] extra
    code = ("import sys; sys.modules['distributed'] = None\n"
            "from workbench.cli import main\n"
            "sys.exit(main(['select', '--executor', 'dask://127.0.0.1:8786']))")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 2
    assert "dask.distributed is not installed" in result.stderr and '".[cluster]"' in result.stderr
    assert "Traceback" not in result.stderr


def test_serve_refuses_a_bad_executor_in_one_line(capsys):
    code = main(["serve", "--port", "0", "--no-record", "--executor", "dask://nohost"])
    err = capsys.readouterr().err
    assert code == 2 and err.strip() == (
        "workbench serve: error: --executor dask://nohost: expected dask://HOST:PORT, e.g. dask://127.0.0.1:8786"
    )
