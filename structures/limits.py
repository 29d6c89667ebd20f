"""Limits on what a file, an upload and a run may hold, and the bounded readers that enforce them.

Hostile or absurd input must end in a one-line :class:`~structures.model.StructureError` that names the
field and the figure, before anything large is allocated: a file is read only up to its limit (so
``/dev/zero`` or a 100 MB upload stop at the limit), JSON nesting is measured before it is parsed (so a
10,000-deep list never reaches Python's recursion limit), and the figures here are the ones every face
(CLI, studio, exports) quotes.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path
from typing import Any

import numpy as np

from .model import StructureError

__all__ = [
    "MAX_JSON_BYTES", "MAX_UPLOAD_BYTES", "MAX_JSON_DEPTH",
    "read_bounded", "check_json_depth", "parse_json", "read_json", "format_bytes",
]

MAX_JSON_BYTES = 64 * 2**20  # a structure or scenario file read from disk (the T2D1 arm is ~20 kB)
MAX_UPLOAD_BYTES = 8 * 2**20  # a file uploaded into the studio
MAX_JSON_DEPTH = 64  # nesting of lists and objects (the formats need 4; meta and params a few more)

_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def format_bytes(n: float) -> str:
    """``12345678`` -> ``'11.8 MiB'``: sizes in messages."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover - loop returns


def read_bounded(path: str | os.PathLike, limit: int, label: str | None = None) -> bytes:
    """The bytes of ``path``, refusing a file larger than ``limit`` bytes without reading past the limit.

    Devices, pipes and other non-regular files are refused (``/dev/zero`` never ends). Every failure is a
    StructureError starting with ``label`` (default: the path).
    """
    label = str(path) if label is None else label
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise StructureError(f"{label}: file not found") from None
    except OSError as exc:
        raise StructureError(f"{label}: cannot read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise StructureError(f"{label}: is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise StructureError(f"{label}: not a regular file (devices and pipes are not read)")
    if st.st_size > limit:
        raise StructureError(f"{label}: file too large ({format_bytes(st.st_size)}; the limit is "
                             f"{format_bytes(limit)})")
    try:
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise StructureError(f"{label}: cannot read ({exc.strerror or exc})") from None
    if len(data) > limit:  # grew while we looked
        raise StructureError(f"{label}: file too large (more than {format_bytes(limit)})")
    return data


def check_json_depth(text: str, label: str, limit: int = MAX_JSON_DEPTH) -> None:
    """Refuse JSON text whose lists and objects nest deeper than ``limit``, without parsing it (linear
    time, no recursion): string literals are removed, then the running count of brackets is taken."""
    if text.count("[") + text.count("{") <= limit:
        return
    bare = _STRING.sub("", text)
    codes = np.frombuffer(bare.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    step = np.zeros(codes.shape, dtype=np.int32)
    step[(codes == ord("[")) | (codes == ord("{"))] = 1
    step[(codes == ord("]")) | (codes == ord("}"))] = -1
    depth = int(np.cumsum(step).max(initial=0))
    if depth > limit:
        raise StructureError(f"{label}: lists and objects nested {depth} deep; at most {limit} levels are read")


class _DuplicateKey(ValueError):
    pass


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def parse_json(data: bytes | str, label: str, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Parse JSON text (bytes are UTF-8, a BOM allowed): size, nesting and duplicate keys checked first.

    Every failure is a StructureError ``"<label>: ..."``.
    """
    if len(data) > max_bytes:
        raise StructureError(f"{label}: too large ({format_bytes(len(data))}; the limit is "
                             f"{format_bytes(max_bytes)})")
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise StructureError(f"{label}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    else:
        text = data[1:] if data.startswith("\ufeff") else data
    check_json_depth(text, label)
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except _DuplicateKey as exc:
        raise StructureError(f"{label}: invalid JSON: key {exc.args[0]!r} appears twice in one object") from None
    except json.JSONDecodeError as exc:
        raise StructureError(f"{label}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise StructureError(f"{label}: invalid JSON: nested too deeply") from None


def read_json(path: str | os.PathLike, label: str | None = None, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Read and parse a JSON file within the limits (see :func:`read_bounded`, :func:`parse_json`)."""
    label = str(path) if label is None else label
    return parse_json(read_bounded(path, max_bytes, label), label, max_bytes)
