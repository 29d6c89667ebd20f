"""The solver's kernels ahead of their first use: compile them (a cold cache) or load them from numba's
on-disk cache (warm), and tell beforehand which of the two it will be.

numba compiles a kernel of :mod:`structures.kernels` on its first call, for that call's argument types,
and keeps the machine code on disk (``cache=True``; in ``__pycache__`` or ``$NUMBA_CACHE_DIR``). On a clean
clone, or after ``kernels.py`` changed, the first run therefore compiles: about 16 s on two cores, against
a fraction of a second to load. Every caller hands the kernels the same types (float64 and int64 arrays,
C-contiguous and writable; ``strings.string_arrays``, ``Dynamics``), so each kernel compiles exactly once;
:func:`warm_up` calls the six that Python calls — the RK4 loop, the projection, the accelerations, the
string law, the member clearance every run records and the compiled closed loop (``structures.fastloop``) —
through the package's own paths on a tiny structure, so they compile for exactly those types and a later
run finds them ready.

Faces: ``tensegrity simulate`` says so in one line when :func:`cache_is_cold` (and warms up before its
progress bar); the studio starts :func:`start` the moment it starts, and its status line reads
:func:`current` until the kernels are ready.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Sequence

__all__ = ["ENTRY_POINTS", "COLD_COMPILE_S", "cache_is_cold", "warm_up", "Warmup", "start", "current"]

#: the kernels Python calls (their callees compile with them)
ENTRY_POINTS = ("_rk4_steps", "_project", "_accel", "string_gammas", "member_clearance", "member_clearance_frames",
                "closed_loop_steps")
#: s: what a cold compile of :data:`ENTRY_POINTS` takes on the project's machine (2 cores), for messages
#: (benchmarks/bench_coldstart.py measures it: the warm-up on an empty cache 16.1-16.4 s on an idle machine,
#: 2026-12-15; the compiled closed loop is about 3 s of it)
COLD_COMPILE_S = 16


def _dispatchers() -> list:
    from . import kernels

    return [getattr(kernels, name) for name in ENTRY_POINTS]


def _cached(dispatcher) -> bool:
    """Whether numba's on-disk cache holds machine code of ``dispatcher`` for its current source and this
    machine (any signature: the callers pass one). Reads numba's cache index (numba 0.6x internals); when
    that cannot be read, False: the worst outcome is a message about a compile that then takes no time."""
    try:
        impl = dispatcher._cache
        index = impl._cache_file._load_index()  # {} when missing or stale (kernels.py edited since)
        codegen = dispatcher.targetctx.codegen()
        return any(impl._index_key(key[0], codegen) == key for key in index)
    except Exception:  # noqa: BLE001 - no cache (NullCache), or numba's internals moved
        return False


def cache_is_cold() -> bool:
    """True when a kernel Python calls is neither loaded in this process nor in numba's on-disk cache: the
    next run compiles (about :data:`COLD_COMPILE_S` s). Cheap (reads the cache index, compiles nothing)."""
    return not all(_ready(d) for d in _dispatchers())


def _ready(dispatcher) -> bool:
    """Compiled in this process, or in the on-disk cache; a plain function (``NUMBA_DISABLE_JIT=1``) never
    compiles."""
    if not hasattr(dispatcher, "signatures"):
        return True
    return bool(dispatcher.signatures) or _cached(dispatcher)


def warm_up() -> float:
    """Compile or load every kernel of :data:`ENTRY_POINTS` for the types the package passes them, by one
    step of each path on a tiny structure (the T-bar): the projection, the accelerations and string law,
    the RK4 loop, the clearance and two steps of a closed loop (the first step's answer is Python's, the
    second the compiled loop's). Returns the wall time it took, s."""
    import numpy as np

    from . import collisions, presets
    from .control import ControlSpec, Controller, Objective
    from .dynamics import Dynamics
    from .fastloop import FastLoop
    from .integrate import project_state, rk4

    t0 = time.perf_counter()
    s = presets.build("tbar")
    dyn = Dynamics(s)
    N, Nd, _ = project_state(dyn, s.N, np.zeros((3, s.n)))  # _project
    dyn.accelerations(N, Nd)  # string_gammas, _accel
    rk4(dyn, N, Nd, 1e-3, 1)  # _rk4_steps (its elastic-law and held-gamma paths are one specialisation)
    collisions.clearance(s, N)  # member_clearance
    collisions.run_clearance(s, N[None])  # member_clearance_frames (every run records its clearance)
    Y, zero = N[:2, :1], np.zeros((2, 1))
    ctrl = Controller(dyn, ControlSpec((Objective.make("position", [0], "xy", lambda t: (Y, zero, zero)),)))
    ctrl.precompute(1e-3 * np.arange(3))
    first = ctrl.step(0.0, N, Nd)  # the Python path's first answer sets the warm start, as in a LiveRun
    FastLoop(dyn, ctrl, 1e-3).run(N, Nd, first.gamma, 0, 2, 1)  # closed_loop_steps (whatever the environment)
    return time.perf_counter() - t0


class Warmup:
    """A warm-up running in a background thread (daemon: it never holds up an exit).

    Attributes:
        cold: whether it compiles (:func:`cache_is_cold` when it started), rather than loads.
        ready: set when it is done (also after a failure).
        seconds: how long it took, s (None until ready).
        error: why it failed (None: it did not); a run then compiles on its own as it would have.
    """

    def __init__(self, modules: Sequence[str] = ()):
        self.cold = cache_is_cold()
        self.ready = threading.Event()
        self.seconds: float | None = None
        self.error: str | None = None
        self._modules = tuple(modules)
        self._thread = threading.Thread(target=self._run, name="tensegrity-warmup", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0 = time.perf_counter()
        try:
            warm_up()
            for name in self._modules:  # what the first run imports too (the controller: cvxpy, clarabel)
                importlib.import_module(name)
        except Exception as exc:  # noqa: BLE001 - the warm-up is an optimisation: a run compiles by itself
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.seconds = time.perf_counter() - t0
            self.ready.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until ready (or ``timeout`` s); whether it is."""
        return self.ready.wait(timeout)


_current: Warmup | None = None
_lock = threading.Lock()


def start(modules: Sequence[str] = ()) -> Warmup:
    """This process's warm-up, started now in a background thread, or the one already started (one per
    process: the kernels are the process's). ``modules``: also import these (by name) in it."""
    global _current
    with _lock:
        if _current is None:
            _current = Warmup(modules)
        return _current


def current() -> Warmup | None:
    """The warm-up :func:`start` started in this process (None: none)."""
    return _current
