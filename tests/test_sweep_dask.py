"""Design sweeps on Dask (structures.sweep.runner): a LocalCluster's rows equal the same cases run serially,
bit for bit; a worker killed mid-sweep loses nothing; a sweep process killed outright resumes without running
a recorded case again and ends with the table an uninterrupted sweep writes. One LocalCluster serves the
module (each start costs seconds)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from structures.sweep import results as sweep_results
from structures.sweep import run_serial, run_sweep, sweep_from_dict
from test_sweep import exact, tbar_sweep

POLL_S = 0.05
TIMEOUT_S = 240.0


def _wait(condition, what: str, timeout: float = TIMEOUT_S):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = condition()
        if value:
            return value
        time.sleep(POLL_S)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, scheduler_kwargs={"dashboard": False},
                           dashboard_address=None)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def longer_sweep(n: int, duration: float = 2.0) -> dict:
    """``n`` T-bar cases of ``duration`` s (dt 0.01: a few tenths of a second each)."""
    d = tbar_sweep(parameters=[{"name": "psi", "path": "control.objectives[0].psi", "range": [2.0, 4.0],
                                "num": n}])
    d["scenario"]["duration"] = duration
    return d


def test_local_cluster_equals_serial_to_the_bit(client, tmp_path):
    sw = sweep_from_dict(tbar_sweep())
    on_dask = run_sweep(sw, tmp_path / "dask", client=client)
    serial = run_serial(sw)
    assert on_dask.workers == 2 and on_dask.ran == 6
    assert exact(on_dask.rows) == exact(serial.rows)  # every metric column compared with ==
    assert [r["case"] for r in sweep_results.read_table(tmp_path / "dask")] == list(range(6))
    assert {r["status"] for r in serial.rows} == {"ok"}


def test_worker_killed_mid_sweep_loses_nothing(client, tmp_path):
    sw = sweep_from_dict(longer_sweep(16))
    done: dict = {}
    thread = threading.Thread(target=lambda: done.update(run=run_sweep(sw, tmp_path / "out", client=client)))
    thread.start()
    busy = _wait(lambda: [w for w, tasks in client.processing().items()
                          if any(str(t).startswith("tensegrity-cases-") for t in tasks)], "a case in flight")
    pids = client.run(os.getpid)
    os.kill(pids[busy[0]], signal.SIGKILL)  # the worker dies with its case; its nanny starts another
    thread.join(TIMEOUT_S)
    assert not thread.is_alive()
    rows = done["run"].rows
    assert len(rows) == 16 and {r["status"] for r in rows} == {"ok"}
    assert exact(rows) == exact(run_serial(sw).rows)
    assert len(sweep_results.read_rows(tmp_path / "out")) == 16


def test_sweep_process_killed_then_resumed(tmp_path):
    d = longer_sweep(100, duration=10.0)  # seconds of cases, whichever closed loop runs them
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps(d))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "studio", "sweep", str(path), "--out", str(out), "--workers", "1",
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        _wait(lambda: len(sweep_results.read_rows(out)) >= 2 or proc.poll() is not None, "rows written")
        assert proc.poll() is None, proc.stderr.read().decode()
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its cluster, at once, mid-sweep
        proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.stderr.close()
    before = sweep_results.read_rows(out)  # every part renamed into place is whole
    assert 2 <= len(before) < 100, len(before)
    assert not (out / "results.parquet").exists()
    sw = sweep_from_dict(d)
    resumed = run_serial(sw, out)
    assert (resumed.skipped, resumed.ran) == (len(before), 100 - len(before))  # no recorded case runs again
    assert exact(resumed.rows) == exact(run_serial(sw).rows)
    assert exact(sweep_results.read_table(out)) == exact(resumed.rows)
    recorded = [r["key"] for p in sorted((out / "parts").glob("part-*.parquet"))
                for r in pq.read_table(p).to_pylist()]
    assert sorted(recorded) == sorted(r["key"] for r in resumed.rows)  # each case once


def test_example_08_sweeps_the_arm_and_loads_the_best_case(tmp_path):
    example = Path(__file__).resolve().parents[1] / "examples" / "08_sweep.py"
    p = subprocess.run([sys.executable, str(example), str(tmp_path / "arm")], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].startswith("9 cases, 9 run on ") and len([ln for ln in lines if ln.startswith("psi ")]) == 9
    assert "least peak error under 500 N: case 9 of 9, psi 80, deployed in 3.0 s" in p.stdout
    assert {"results.parquet", "sweep.html", "sweep_pareto.png"} <= {f.name for f in (tmp_path / "arm").iterdir()}


def test_a_task_that_fails_is_split_and_only_the_case_at_fault_recorded_failed(client):
    """A batch whose task fails (here: one case's arguments cannot even be unpacked by the cluster) is run
    again case by case: the others of its batch are rows as usual, the case at fault a failed row, the sweep
    whole."""
    import dataclasses

    from structures.sweep import cases, runner
    from structures.sweep.cases import fingerprint

    def explode():
        raise ValueError("cannot be unpacked here")

    class Bomb:  # a local class: pickled by value, unpickling it calls explode
        def __reduce__(self):
            return explode, ()

    sw = sweep_from_dict(tbar_sweep())
    todo = cases(sw)
    todo[1] = dataclasses.replace(todo[1], values={**todo[1].values, "psi": Bomb()})
    fp = fingerprint(sw)
    client.register_plugin(runner._SweepPlugin(fp, sw), name="test-split")
    rows = {r["case"]: r for r in runner._dask_rows(client, fp, sw, todo, 3)}
    assert sorted(rows) == list(range(6))
    assert rows[1]["status"] == "failed" and rows[1]["message"].startswith("the case could not be run: ")
    assert {rows[i]["status"] for i in (0, 2, 3, 4, 5)} == {"ok"}  # case 1's batch mates ran after all
