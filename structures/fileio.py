"""Atomic file writing: a temporary file in the target's folder, then a rename, so a reader sees either the
old file or the complete new one and a failure never leaves a half-written file behind."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from .model import StructureError

__all__ = ["atomic_path", "atomic_write", "atomic_write_text", "json_default"]


def _umask() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o022


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, field: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix, so writers that pick a format by it still
    work); when the block ends normally the file is fsynced and renamed over ``path``, keeping an existing
    file's permissions. Any error (KeyboardInterrupt included) removes the temporary file and leaves
    ``path`` as it was; OSErrors become StructureError naming ``field`` and the path.
    """
    target = Path(path)
    prefix = f"{field}: " if field else ""
    if not target.parent.is_dir():
        raise StructureError(f"{prefix}{target}: cannot write: folder {str(target.parent)!r} does not exist")
    try:
        mode = target.stat().st_mode & 0o7777
    except OSError:
        mode = 0o666 & ~_umask()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}", dir=target.parent)
        os.close(fd)
    except OSError as exc:
        raise StructureError(f"{prefix}{target}: cannot write ({exc.strerror or exc})") from None
    try:
        yield Path(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise StructureError(f"{prefix}{target}: cannot write ({exc.strerror or exc})") from None
        raise


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> None:
    """Call ``write(f)`` on a binary temporary file beside ``path``, then rename it over ``path`` (see
    :func:`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)`` for numpy scalars and arrays."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8, LF line ends) to ``path`` atomically (see :func:`atomic_write`)."""
    data = text.encode("utf-8")
    atomic_write(path, lambda f: f.write(data))
