"""Atomic file writing: a temporary file in the target's folder, then a rename, so a reader sees either the
old file or the complete new one and a failure never leaves a half-written file behind.

Temporaries are hidden files named ``.tensegrity-tmp.<writer pid>.<target stem>.<random><suffix>``: a
writer killed outright (kill -9, a power cut) cannot remove its own, so every write first sweeps the
target's folder of those whose writer no longer runs on this machine or that nobody has touched for
:data:`STALE_TEMP_SECONDS`."""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from .model import StructureError

__all__ = ["atomic_path", "atomic_write", "atomic_write_text", "json_default", "sweep_stale_temporaries",
           "TEMP_PREFIX", "STALE_TEMP_SECONDS"]

TEMP_PREFIX = ".tensegrity-tmp."  # every temporary this module writes starts so, then the writer's pid
STALE_TEMP_SECONDS = 3600.0  # a temporary untouched this long is stale even if its pid runs (pid reuse)
_TEMP = re.compile(re.escape(TEMP_PREFIX) + r"(\d{1,10})\.")
#: the temporaries of earlier versions (".<stem>.<mkstemp's 8 characters>.tmp<suffix>"): swept when stale
_OLD_TEMP = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp(\.[A-Za-z0-9]{1,8})?")


def _umask() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o022


def _running(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except (OSError, OverflowError):
        return False
    return True


def sweep_stale_temporaries(folder: str | os.PathLike, max_age_s: float = STALE_TEMP_SECONDS) -> list[Path]:
    """Remove the temporaries killed writers left in ``folder`` (see the module docstring): files named
    ``.tensegrity-tmp.<pid>.*`` whose pid no longer runs, or untouched for ``max_age_s`` seconds, and the
    earlier versions' ``.<stem>.<random>.tmp<suffix>`` files untouched that long. Folders and everything
    else are left alone; a file that cannot be removed is skipped. Returns the removed paths."""
    removed: list[Path] = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _TEMP.match(e.name)
        if m is None and not _OLD_TEMP.fullmatch(e.name):
            continue
        try:
            st = e.stat(follow_symlinks=False)
            if e.is_dir(follow_symlinks=False):
                continue
            old = now - st.st_mtime > max_age_s
            if old or (m is not None and not _running(int(m.group(1)))):
                os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:
            continue
    return removed


def _temp_prefix(target: Path) -> str:
    """``.tensegrity-tmp.<pid>.<stem>.`` (a temporary of a temporary names the real target's stem)."""
    stem = target.stem
    m = _TEMP.match(stem)
    if m is not None:
        stem = stem[m.end():]
    return f"{TEMP_PREFIX}{os.getpid()}.{stem[:80]}."


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, field: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix, so writers that pick a format by it still
    work); when the block ends normally the file is fsynced and renamed over ``path``, keeping an existing
    file's permissions. Any error (KeyboardInterrupt included) removes the temporary file and leaves
    ``path`` as it was; OSErrors become StructureError naming ``field`` and the path. Stale temporaries of
    killed writers in the folder are swept first (:func:`sweep_stale_temporaries`).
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
        sweep_stale_temporaries(target.parent)
        fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(target), suffix=target.suffix, dir=target.parent)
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
