"""Design sweeps (issue 14): many closed-loop runs of one scenario with parameters varied, on Dask.

- :mod:`.spec`: the ``tensegrity-sweep/1`` file (:func:`load_sweep`, :func:`sweep_from_dict`).
- :mod:`.cases`: each case's values (grid or Latin hypercube), key and scenario (:func:`case_scenario`).
- :mod:`.metrics`: the figures recorded of one run.
- :mod:`.runner`: :func:`run_case`, :func:`run_serial`, :func:`run_sweep` (dask.distributed).
- :mod:`.results`: one Parquet row per case, written as cases finish; resume by key.
- :mod:`.plots`: metric against parameter and a Pareto front, as PNG and as one self-contained HTML page.

Imports of Dask, pyarrow and matplotlib wait until a sweep is run, read or drawn.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

from .cases import Case, case_scenario, cases
from .metrics import METRICS
from .spec import SWEEP_FORMAT, Sweep, load_sweep, sweep_from_dict

if TYPE_CHECKING:
    from .runner import SweepRun

__all__ = ["SWEEP_FORMAT", "METRICS", "Sweep", "Case", "load_sweep", "sweep_from_dict", "cases", "case_scenario",
           "run_serial", "run_sweep", "read_table"]


def run_serial(sweep: Sweep, out: str | os.PathLike | None = None, **kwargs: Any) -> "SweepRun":
    """:func:`structures.sweep.runner.run_serial` (imported on first use: it imports Dask)."""
    from .runner import run_serial as run

    return run(sweep, out, **kwargs)


def run_sweep(sweep: Sweep, out: str | os.PathLike | None = None, **kwargs: Any) -> "SweepRun":
    """:func:`structures.sweep.runner.run_sweep` (imported on first use: it imports Dask)."""
    from .runner import run_sweep as run

    return run(sweep, out, **kwargs)


def read_table(path: str | os.PathLike) -> list[dict]:
    """:func:`structures.sweep.results.read_table`: the rows of a results.parquet or a sweep folder."""
    from .results import read_table as read

    return read(path)
