"""A sweep's results on disk: one Parquet row per case, written as it finishes, always readable.

Layout of the output folder::

    DIR/parts/part-*.parquet   rows as they finish, one file per flushed batch (atomic: temporary + rename)
    DIR/results.parquet        the sweep's table, one row per case in case order (written at the end)
    DIR/results.csv            the same for a spreadsheet
    DIR/sweep.json             the sweep that ran, scenario inline

A part file is renamed into place only when complete (:func:`structures.fileio.atomic_path`), so a sweep
killed at any moment leaves every part readable and loses at most the rows not yet flushed; those cases run
again on resume. Every row carries its case's key, so a resumed sweep skips the keys already present
(whatever sweep wrote them: an equal case is one case) and a key recorded twice is read once.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from ..fileio import atomic_path
from ..model import StructureError
from . import metrics as metrics_mod
from .spec import Sweep

__all__ = ["schema", "write_part", "read_rows", "compact_parts", "write_table", "read_table", "PARTS"]

PARTS = "parts"
_ARROW_TYPES = {"int": "int64", "float": "float64", "bool": "bool_", "json": "string", "str": "string"}


def _pa():
    import pyarrow as pa

    return pa


def schema(sweep: Sweep):
    """The results table's pyarrow schema: case, key, the parameters, status, message, the metrics."""
    pa = _pa()
    kind = lambda k: getattr(pa, _ARROW_TYPES[k])()  # noqa: E731
    fields = [pa.field("case", pa.int64()), pa.field("key", pa.string())]
    fields += [pa.field(p.name, kind(p.column_type)) for p in sweep.parameters]
    fields += [pa.field("status", pa.string()), pa.field("message", pa.string())]
    fields += [pa.field(m, kind(metrics_mod.TYPES[m])) for m in sweep.metrics]
    return pa.schema(fields)


def _table(rows: Sequence[dict], sch) -> Any:
    pa = _pa()
    return pa.Table.from_pylist([{f.name: r.get(f.name) for f in sch} for r in rows], schema=sch)


def write_part(out: Path, rows: Sequence[dict], sch) -> Path:
    """Write ``rows`` as a new part file of ``out``, atomically; returns its path."""
    import pyarrow.parquet as pq

    folder = out / PARTS
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"part-{time.time_ns():020d}-{os.getpid()}.parquet"
    with atomic_path(path, "--out") as tmp:
        pq.write_table(_table(rows, sch), tmp)
    return path


def _part_files(out: Path) -> list[Path]:
    folder = out / PARTS
    return sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []


def read_rows(out: Path) -> dict[str, dict]:
    """Every recorded row of ``out``'s parts by key (the first of a key recorded twice), as dicts."""
    import pyarrow.parquet as pq

    rows: dict[str, dict] = {}
    for path in _part_files(out):
        try:
            part = pq.read_table(path).to_pylist()
        except Exception as exc:  # noqa: BLE001 - a foreign or damaged file: say which
            raise StructureError(f"{path}: cannot read this results part ({type(exc).__name__}); move it away "
                                 f"to resume") from None
        for r in part:
            rows.setdefault(r.get("key"), r)
    return rows


def compact_parts(out: Path, rows: Iterable[dict], sch) -> None:
    """Replace the part files by one holding ``rows`` (written first, so a crash in between only leaves keys
    recorded twice, which are read once)."""
    old = _part_files(out)
    rows = list(rows)
    if len(old) <= 1 or not rows:
        return
    write_part(out, rows, sch)
    for path in old:
        path.unlink(missing_ok=True)


def write_table(out: Path, rows: Sequence[dict], sch) -> tuple[Path, Path]:
    """``results.parquet`` and ``results.csv`` of ``rows`` (in the order given), each written atomically."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    table = _table(rows, sch)
    paths = out / "results.parquet", out / "results.csv"
    with atomic_path(paths[0], "--out") as tmp:
        pq.write_table(table, tmp)
    with atomic_path(paths[1], "--out") as tmp:
        pcsv.write_csv(_spreadsheet_safe(table), tmp)
    return paths


#: a text cell a spreadsheet would read as a formula (OWASP's "CSV injection": =, +, -, @, tab, CR)
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def _spreadsheet_safe(table: Any) -> Any:
    """``table`` with every text cell that starts like a formula prefixed by an apostrophe, so a spreadsheet
    shows it as text (the CSV only: the Parquet table keeps the values as they are). Numbers are never text
    here, so a negative number is untouched."""
    pa = _pa()
    for i, field in enumerate(table.schema):
        if not pa.types.is_string(field.type):
            continue
        values = table.column(i).to_pylist()
        if any(isinstance(v, str) and v.startswith(_FORMULA_START) for v in values):
            safe = [f"'{v}" if isinstance(v, str) and v.startswith(_FORMULA_START) else v for v in values]
            table = table.set_column(i, field, pa.array(safe, type=field.type))
    return table


def read_table(path: str | os.PathLike) -> list[dict]:
    """The rows of a ``results.parquet`` (or a sweep folder holding one), as dicts."""
    import pyarrow.parquet as pq

    p = Path(path)
    p = p / "results.parquet" if p.is_dir() else p
    try:
        return pq.read_table(p).to_pylist()
    except FileNotFoundError:
        raise StructureError(f"{p}: no such results file") from None
    except Exception as exc:  # noqa: BLE001
        raise StructureError(f"{p}: cannot read the results ({type(exc).__name__})") from None
