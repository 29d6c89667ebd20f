"""Running a sweep's cases: one case (:func:`run_case`, the same function everywhere), serially in this process
(:func:`run_serial`) or on Dask (:func:`run_sweep`): a ``dask.distributed.LocalCluster`` of processes, one
single-threaded worker per core, by default, or any scheduler by its address, unchanged.

Each worker holds the sweep once (a worker plugin, given again to a worker that joins or restarts) and has its
kernels compiled or loaded (:func:`structures.warmup.warm_up`) before its first case. A task runs a batch of
up to :data:`MAX_BATCH` cases (:func:`batch_size`: fewer scheduler round trips for short cases, while every
worker still gets several tasks). Rows are written as they finish (:mod:`structures.sweep.results`); a case
already recorded (by key) is not run again. A case that diverges, breaks a rule or raises is a row with its
status and message; a worker that dies mid-case loses
nothing: the scheduler runs the task again on another worker (Dask's ``allowed-failures``, 3 by default);
a task that still fails is run again case by case, and only the case at fault becomes a row with status
``failed``.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import os
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from ..fileio import atomic_write_text
from ..formats import scenario_from_dict
from ..model import StructureError
from . import metrics as metrics_mod
from . import results
from .cases import Case, apply_values, cases, fingerprint, resolve_recipe
from .spec import Sweep

__all__ = ["run_case", "run_serial", "run_sweep", "batch_size", "SweepRun", "FLUSH_ROWS", "FLUSH_S", "RETRIES",
           "MAX_BATCH"]

#: rows are written to a new part file when this many are waiting, or at most this many seconds after one arrives
FLUSH_ROWS = 64
FLUSH_S = 1.0
#: cases per Dask task at most, and the tasks each worker gets at least (:func:`batch_size`)
MAX_BATCH = 8
TASKS_PER_WORKER = 16
#: times a case that raised an unexpected error is resubmitted (a case's own errors are rows, not raised)
RETRIES = 1
_MESSAGE_CHARS = 300
#: modules a worker imports before its first case, so that no case's wall time holds them
WORKER_IMPORTS = ("structures.simulate", "structures.control", "structures.reports")


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """What a sweep did: ``rows`` (one per case, in case order), how many cases were ``skipped`` (recorded
    before) and ``ran`` now, the engine's ``workers``, and the ``wall_s`` of running them (s)."""

    rows: list[dict]
    skipped: int
    ran: int
    workers: int
    wall_s: float
    files: tuple[Path, ...] = ()

    def counts(self) -> dict[str, int]:
        """Rows per status."""
        out = {s: 0 for s in metrics_mod.STATUSES}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out


# ====================================================================== one case

def _one_line(text: str) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= _MESSAGE_CHARS else line[:_MESSAGE_CHARS - 3] + "..."


def _column_value(value: Any, column_type: str) -> Any:
    return json.dumps(value, sort_keys=True) if column_type == "json" else value


def _case_columns(sweep: Sweep, case: Case) -> dict[str, Any]:
    """A row's case index and parameter columns, as this sweep names them (a row recorded by another sweep
    with the same case may have numbered or named them otherwise)."""
    return {"case": case.index, **{p.name: _column_value(case.values[p.name], p.column_type)
                                   for p in sweep.parameters}}


def _row(sweep: Sweep, case: Case, status: str, message: str, figures: dict[str, Any]) -> dict:
    row: dict[str, Any] = {"key": case.key, **_case_columns(sweep, case)}
    row.update(status=status, message=message)
    row.update({m: figures.get(m) for m in sweep.metrics})
    return row


def run_case(sweep: Sweep, case: Case) -> dict:
    """Build and run one case, and its results row: the parameters, ``status`` (ok, diverged, failed),
    ``message`` (why it diverged or failed; "" when ok) and the metrics. Never raises for the case's own
    faults: a scenario the values make invalid, a recipe that does not build, a controller that fails."""
    from ..simulate import simulate

    t0 = time.perf_counter()
    figures = metrics_mod.empty_metrics()
    try:
        scenario = scenario_from_dict(resolve_recipe(*apply_values(sweep, case.values)), source=f"case {case.index + 1}")
        traj = simulate(scenario.structure, **scenario.simulate_kwargs())
        figures.update(metrics_mod.run_metrics(traj, scenario, sweep.reach_tolerance))
        status = metrics_mod.STATUS_OK if traj.ok else metrics_mod.STATUS_DIVERGED
        message = "" if traj.ok else traj.status
    except StructureError as exc:
        status, message = metrics_mod.STATUS_FAILED, _one_line(str(exc))
    except Exception as exc:  # noqa: BLE001 - a case that raises is a row, never a crashed sweep
        where = traceback.extract_tb(exc.__traceback__)[-1]
        status = metrics_mod.STATUS_FAILED
        message = _one_line(f"{type(exc).__name__}: {exc} ({Path(where.filename).name}:{where.lineno})")
    figures["wall_s"] = time.perf_counter() - t0
    return _row(sweep, case, status, message, figures)


# ====================================================================== recording rows

class _Recorder:
    """Rows into part files: flushed when :data:`FLUSH_ROWS` are waiting, and otherwise by a timer at most
    :data:`FLUSH_S` after a row arrives (so a killed sweep loses at most its last second of rows)."""

    def __init__(self, out: Path | None, sch: Any):
        self.out, self.schema = out, sch
        self.waiting: list[dict] = []
        self.lock = threading.Lock()
        self.timer: threading.Timer | None = None
        self.error: BaseException | None = None  # a write that failed in the timer's thread, raised here

    def add(self, row: dict) -> None:
        self._raise()
        with self.lock:
            self.waiting.append(row)
            full = len(self.waiting) >= FLUSH_ROWS
            if not full and self.timer is None:
                self.timer = threading.Timer(FLUSH_S, self._write)
                self.timer.daemon = True
                self.timer.start()
        if full:
            self.flush()

    def flush(self) -> None:
        """Write what waits now; a failed write (here or in the timer's thread) is raised."""
        self._write()
        self._raise()

    def _write(self) -> None:
        with self.lock:
            if self.timer is not None:
                self.timer.cancel()
                self.timer = None
            rows, self.waiting = self.waiting, []
            if self.out is not None and rows:
                try:
                    results.write_part(self.out, rows, self.schema)
                except BaseException as exc:  # noqa: BLE001 - kept for the main thread (the timer's has no caller)
                    self.waiting, self.error = rows + self.waiting, exc

    def _raise(self) -> None:
        if self.error is not None:
            exc, self.error = self.error, None
            raise exc


def _folder_rows(sweep: Sweep, out: Path) -> dict[str, dict]:
    """Every row the results folder ``out`` holds, by key (empty when it is new), after refusing, before
    anything is run or written: ``out`` a file; ``out`` holding rows of which none is one of this sweep's
    cases (another sweep's results: writing there would leave its plots and parts beside these). A folder
    sharing some cases with the sweep is the sweep extended or changed: its rows are reused, the others
    kept."""
    if out.exists() and not out.is_dir():
        raise StructureError(f"--out {out}: exists and is not a folder")
    if not out.is_dir():
        return {}
    rows = results.read_rows(out)
    if rows and not {c.key for c in cases(sweep)} & set(rows):
        name = ""
        try:
            name = str(json.loads((out / "sweep.json").read_text()).get("name") or "")
        except (OSError, ValueError, AttributeError):
            pass
        raise StructureError(f"--out {out}: holds the results of another sweep{f' ({name!r})' if name else ''}: "
                             f"{len(rows)} cases, none of them this one's; choose another folder or move that one")
    return rows


def recorded(sweep: Sweep, out: str | Path) -> dict[str, dict]:
    """The rows the results folder ``out`` holds for ``sweep``'s cases, by key; refused as
    :func:`_folder_rows` says (the CLI asks before it draws its progress bar)."""
    keys = {c.key for c in cases(sweep)}
    return {k: r for k, r in _folder_rows(sweep, Path(out)).items() if k in keys}


def _prepare(sweep: Sweep, out: Path | None) -> tuple[list[Case], dict[str, dict]]:
    """The sweep's cases and every row ``out`` already holds (:func:`_folder_rows`, read once), by key;
    ``sweep.json`` written."""
    all_cases = cases(sweep)
    if out is None:
        return all_cases, {}
    rows = _folder_rows(sweep, out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StructureError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None
    atomic_write_text(out / "sweep.json", json.dumps(sweep.to_dict(), indent=1, allow_nan=False) + "\n")
    return all_cases, rows


def _record(sweep: Sweep, out: Path | None, all_cases: list[Case], recorded: dict[str, dict],
            rows: Iterator[dict], progress: Callable[[int, int], None] | None) -> list[dict]:
    """Write each new row as it comes; the sweep's rows in case order (recorded ones renumbered to this
    sweep's case index)."""
    sch = results.schema(sweep)
    recorder = _Recorder(out, sch)
    done = sum(c.key in recorded for c in all_cases)
    if progress is not None:
        progress(done, len(all_cases))
    new: dict[str, dict] = {}
    try:
        for row in rows:
            new[row["key"]] = row
            recorder.add(row)
            if progress is not None:
                progress(done + len(new), len(all_cases))
    finally:
        recorder.flush()
    table = [{**(new.get(c.key) or recorded[c.key]), **_case_columns(sweep, c)} for c in all_cases
             if c.key in new or c.key in recorded]
    if out is not None:
        every = {**recorded, **new}
        if set(every) <= {c.key for c in all_cases}:  # parts of this sweep alone: one file holds them
            results.compact_parts(out, table, sch)
    return table


def _finish(sweep: Sweep, out: Path | None, table: list[dict], skipped: int, ran: int, workers: int,
            wall: float) -> SweepRun:
    files: tuple[Path, ...] = ()
    if out is not None and table:
        files = results.write_table(out, table, results.schema(sweep))
    return SweepRun(table, skipped, ran, workers, wall, files)


def run_serial(sweep: Sweep, out: str | os.PathLike | None = None,
               progress: Callable[[int, int], None] | None = None) -> SweepRun:
    """Run the sweep's cases one after another in this process (the reference a cluster's results equal);
    with ``out``, recorded as :func:`run_sweep` records them (and resumed likewise)."""
    out = None if out is None else Path(out)
    all_cases, recorded = _prepare(sweep, out)
    todo = [c for c in all_cases if c.key not in recorded]
    t0 = time.perf_counter()
    table = _record(sweep, out, all_cases, recorded, (run_case(sweep, c) for c in todo), progress)
    return _finish(sweep, out, table, len(all_cases) - len(todo), len(todo), 1, time.perf_counter() - t0)


# ====================================================================== on Dask

_SWEEPS: dict[str, Sweep] = {}  # on a worker: the sweeps its plugin delivered, by fingerprint


class _SweepPlugin(WorkerPlugin):
    """A Dask worker plugin: gives each worker (also one that joins or restarts later) the sweep, and
    compiles or loads the kernels there before its first case."""

    def __init__(self, fp: str, sweep: Sweep):
        self.name = f"tensegrity-sweep-{fp[:16]}"
        self.fp, self.sweep = fp, sweep

    def setup(self, worker: Any = None) -> None:
        from .. import warmup

        _SWEEPS[self.fp] = self.sweep
        warmup.warm_up()
        for name in WORKER_IMPORTS:  # what the first case would import (the controller: cvxpy, clarabel)
            importlib.import_module(name)

    def teardown(self, worker: Any = None) -> None:
        _SWEEPS.pop(self.fp, None)


def _run_on_worker(fp: str, batch: tuple[Case, ...]) -> list[dict]:
    """A task: the rows of a batch of cases, on a worker that holds the sweep ``fp``."""
    sweep = _SWEEPS.get(fp)
    if sweep is None:
        raise RuntimeError("this worker has not been given the sweep (its plugin did not run)")
    return [run_case(sweep, c) for c in batch]


def batch_size(cases: int, workers: int) -> int:
    """Cases per Dask task: up to :data:`MAX_BATCH` (fewer round trips through the scheduler for short cases),
    while every worker still gets :data:`TASKS_PER_WORKER` tasks or more to balance the load."""
    return max(1, min(MAX_BATCH, cases // max(1, workers * TASKS_PER_WORKER)))


def _client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """A dask.distributed Client of ``scheduler``, or of a new LocalCluster (processes, ``workers`` of one
    thread each, default one per core); and the cluster to close (None for an outside scheduler)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise StructureError(f"--scheduler {scheduler}: cannot connect ({_one_line(str(exc))})") from None
    n = workers or os.cpu_count() or 1
    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, silence_logs=logging.ERROR,
                               scheduler_kwargs={"dashboard": False}, dashboard_address=None)
    except (OSError, RuntimeError) as exc:  # e.g. a script without `if __name__ == "__main__":` (spawned workers)
        why = _one_line(str(exc)) or type(exc).__name__
        raise StructureError(f"cannot start a LocalCluster of {n} worker{'s' if n != 1 else ''} ({why}); a script "
                             f"that runs a sweep must do so under if __name__ == '__main__'") from None
    return Client(cluster), cluster


def _lost_row(sweep: Sweep, case: Case, exc: BaseException) -> dict:
    figures = metrics_mod.empty_metrics()
    return _row(sweep, case, metrics_mod.STATUS_FAILED, _one_line(f"the case could not be run: "
                                                                  f"{type(exc).__name__}: {exc}"), figures)


def _submit(client: Any, fp: str, batch: tuple[Case, ...]) -> Any:
    return client.submit(_run_on_worker, fp, batch, key=f"tensegrity-cases-{batch[0].key[:32]}-{len(batch)}",
                         retries=RETRIES, pure=False)


def _dask_rows(client: Any, fp: str, sweep: Sweep, todo: Sequence[Case], size: int) -> Iterator[dict]:
    """Rows as tasks finish. A batch whose task fails (e.g. KilledWorker: it killed every worker it ran on) is
    run again case by case, so that only the case at fault becomes a failed row."""
    from distributed import as_completed

    batches = {_submit(client, fp, tuple(todo[i:i + size])): tuple(todo[i:i + size])
               for i in range(0, len(todo), size)}
    done = as_completed(list(batches))
    for fut in done:
        batch = batches.pop(fut)
        try:
            rows = fut.result()
        except Exception as exc:  # noqa: BLE001 - the task, not a case, failed: never a crashed sweep
            if len(batch) > 1:
                for c in batch:
                    single = _submit(client, fp, (c,))
                    batches[single] = (c,)
                    done.add(single)
                rows = []
            else:
                rows = [_lost_row(sweep, batch[0], exc)]
        fut.release()
        yield from rows


def run_sweep(sweep: Sweep, out: str | os.PathLike | None = None, *, scheduler: str | None = None,
              workers: int | None = None, progress: Callable[[int, int], None] | None = None,
              client: Any = None) -> SweepRun:
    """Run the sweep on Dask: ``client`` if given, else the scheduler at ``scheduler``, else a LocalCluster
    of ``workers`` single-threaded processes (default one per core). With ``out`` rows are written as they
    finish and cases recorded there before are skipped. ``progress(done, total)`` follows the cases."""
    out = None if out is None else Path(out)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise StructureError(f"--workers: must be a positive whole number, got {workers!r}")
    all_cases, recorded = _prepare(sweep, out)
    todo = [c for c in all_cases if c.key not in recorded]
    if not todo:
        table = _record(sweep, out, all_cases, recorded, iter(()), progress)
        return _finish(sweep, out, table, len(all_cases), 0, 0, 0.0)
    own, cluster = (client, None) if client is not None else _client(scheduler, workers)
    try:
        fp = fingerprint(sweep)
        own.register_plugin(_SweepPlugin(fp, sweep), name=f"tensegrity-sweep-{fp[:16]}")
        n = len(own.scheduler_info(n_workers=-1)["workers"])
        t0 = time.perf_counter()
        rows = _dask_rows(own, fp, sweep, todo, batch_size(len(todo), n))
        table = _record(sweep, out, all_cases, recorded, rows, progress)
        wall = time.perf_counter() - t0
    finally:
        if client is None:
            own.close()
            if cluster is not None:
                cluster.close()
    return _finish(sweep, out, table, len(all_cases) - len(todo), len(todo), n, wall)
