"""Compiled kernels never stay stale after an edit.

numba's ``cache=True`` drops a function's cached machine code when the function's OWN source file changes,
not when a callee in another module does: a cached RK4 loop in one file kept its old copy of a string law
edited in another. So every compiled function lives in ``structures/kernels.py`` (editing any kernel
invalidates them all), which the first test holds; the second edits the string law in a scratch copy of the
package and sees the change in an RK4 run that reuses the cache of the run before.

The first run (structures/warmup.py): every kernel compiles exactly once, for the one set of types the
package passes (so a cold start compiles nothing twice and the warm-up covers every run), the CLI says in
one line when it compiles on a cold cache and says nothing on a warm one, and the studio's status line says
the solver is being prepared while its warm-up runs.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import structures
from structures import presets

PACKAGE = Path(structures.__file__).parent
ASSETS = PACKAGE.parent / "assets"

#: a short RK4 run of the T-bar set moving (strings taut) and its clearance (then the warm-up, which adds
#: the compiled closed loop), printing whether the cache was cold before it
#: (structures.warmup.cache_is_cold) and the final node matrix, as JSON
RUN = """
import json, sys
import numpy as np
import structures
assert structures.__file__.startswith(sys.argv[1]), structures.__file__
from structures import presets, warmup
print(json.dumps(warmup.cache_is_cold()))
from structures.dynamics import Dynamics
from structures.integrate import project_state, rk4
s = presets.build("tbar")
dyn = Dynamics(s)
N, Nd, _ = project_state(dyn, s.N, np.random.default_rng(0).normal(size=(3, s.n)))
r = rk4(dyn, N, Nd, 1e-3, 50, out_every=50)
from structures import collisions
collisions.clearance(s, r.N)  # as every run records its clearance
warmup.warm_up()  # and the compiled closed loop: the cache is whole after this run
print(json.dumps(r.N.tolist()))
"""

LAW = "return L - rho, k * (1.0 - rho / L) + z * sd / ss"

#: the kernels' specialisations (every compiled function of structures.kernels: its signature count) after
#: the command-line run given as argv, and whether the cache is cold afterwards, printed as JSON
SIGNATURES = """
import json, sys
import numba
from structures import kernels, warmup
from studio.cli import main
main(sys.argv[1:])
print(json.dumps({"cold_after": warmup.cache_is_cold(),
                  "signatures": {name: len(f.signatures) for name, f in vars(kernels).items()
                                 if isinstance(f, numba.core.registry.CPUDispatcher)}}))
"""

#: after the warm-up: the entry points' signatures, then those after a short run of every asset and of a
#: one-bar pendulum (its bar's columns are read-only views of the structure's arrays), printed as JSON
COVERED = """
import json, sys
from pathlib import Path
import numpy as np
from structures import formats, kernels, warmup
from structures.model import Structure
from structures.simulate import simulate
warmup.warm_up()
names = warmup.ENTRY_POINTS
before = {n: [str(s) for s in getattr(kernels, n).signatures] for n in names}
for path in sorted(Path(sys.argv[1]).glob("*.json")):
    if json.loads(path.read_text()).get("format") != formats.SCENARIO_FORMAT:
        continue  # structures (run by the scenarios) and sweep files
    obj = formats.load_any(path)
    if isinstance(obj, formats.Scenario):
        kw = obj.simulate_kwargs()
        kw["duration"] = min(kw["duration"], 10 * kw["dt"])  # ten steps: every path, quickly
        kw.pop("output_dt", None)
        simulate(obj.structure, **kw)
pendulum = Structure.build([[0, 0, 0], [1, 0, 0]], [[0, 1]], pinned=[0])
simulate(pendulum, duration=0.01, dt=1e-3, gravity=np.array([0.0, 0.0, -9.81]))
after = {n: [str(s) for s in getattr(kernels, n).signatures] for n in names}
print(json.dumps({"before": before, "after": after}))
"""


def test_only_the_kernel_module_compiles():
    """No module of the package but kernels.py imports numba (so no kernel calls one in another file)."""
    compiling = set()
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, (ast.Import, ast.ImportFrom)) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names.append(node.module)
            if any(name.split(".")[0] == "numba" for name in names):
                compiling.add(path.relative_to(PACKAGE).as_posix())
    assert compiling == {"kernels.py"}


def run_rk4(root: Path, cache: Path) -> tuple[bool, list]:
    """(cache cold before the run, final N) of :data:`RUN` with the package copy under ``root`` and numba's
    cache in ``cache``."""
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", RUN, str(root)], cwd=root, env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    cold, N = out.stdout.strip().splitlines()[-2:]
    return json.loads(cold), json.loads(N)


def test_an_edited_string_law_reaches_a_cached_rk4_run(tmp_path):
    """Scale Eq. A.2 by 2 in a scratch copy after a run filled the cache: the next run (same cache) changes,
    and equals a run with a cold cache. ``cache_is_cold`` says so each time: cold on an empty cache, warm on
    the filled one, cold again once kernels.py changed (numba compiles again)."""
    root = tmp_path / "pkg"
    shutil.copytree(PACKAGE, root / "structures", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    cold, before = run_rk4(root, cache)
    assert cold is True
    assert any(cache.rglob("*.nbi")), "the first run left no cache to be stale"
    assert run_rk4(root, cache) == (False, before)  # warm: loaded, the same result
    kernels = root / "structures" / "kernels.py"
    source = kernels.read_text(encoding="utf-8")
    assert source.count(LAW) == 1, "the string law moved: update LAW"
    kernels.write_text(source.replace(LAW, LAW.replace("k * (1.0", "2.0 * (k * (1.0") + ")"), encoding="utf-8")
    cold, after = run_rk4(root, cache)
    assert cold is True  # stale: the source changed
    assert after != before
    assert run_rk4(root, tmp_path / "cold") == (True, after)


def _python(script: str, *args: str, cache: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``script`` in a fresh interpreter (numba's cache in ``cache``; None: the usual one)."""
    env = dict(os.environ)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    out = subprocess.run([sys.executable, "-c", script, *args], env=env, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_a_cold_cli_run_compiles_each_kernel_once_and_says_so_in_one_line(tmp_path):
    """On an empty cache: one line on stderr names the compile (before the progress bar), every kernel has
    one specialisation (a literal argument or a second dtype would compile one again), and the cache is
    whole afterwards; the same run again (warm) prints no such line."""
    cache = tmp_path / "cache"
    argv = ["simulate", str(ASSETS / "t2d1_deploy.json"), "--out", str(tmp_path / "run"), "--duration", "0.05"]
    cold = _python(SIGNATURES, *argv, cache=cache)
    lines = [line for line in cold.stderr.splitlines() if "compiling the solver" in line]
    assert lines == ["tensegrity: compiling the solver (first run only, about 16 s)"], cold.stderr
    assert cold.stderr.index("compiling the solver") < cold.stderr.index("%|"), "the line comes before the bar"
    report = json.loads(cold.stdout.strip().splitlines()[-1])
    assert report["cold_after"] is False
    # none compiled twice; the solver's entry points once each (the member clearance every run records
    # among them); the segment distance and the avoidance's pair motion, not on a plain run's path, not at all
    sig = report["signatures"]
    assert {n: c for n, c in sig.items() if c > 1} == {}, sig
    from structures.warmup import ENTRY_POINTS

    assert {n: sig[n] for n in ENTRY_POINTS if sig[n] != 1} == {}, sig
    assert sig["segment_distances"] == 0 and sig["pair_motion"] == 0, sig
    warm = _python(SIGNATURES, *argv, cache=cache)
    assert "compiling" not in warm.stderr, warm.stderr
    assert json.loads(warm.stdout.strip().splitlines()[-1])["cold_after"] is False


def test_the_warm_up_compiles_what_every_run_uses():
    """After :func:`structures.warmup.warm_up`, runs of every scenario in assets/ (open and closed loop, RK4
    and DOP853, with gravity, loads and initial states) and of a one-bar pendulum add no specialisation."""
    report = json.loads(_python(COVERED, str(ASSETS)).stdout.strip().splitlines()[-1])
    assert all(len(sigs) == 1 for sigs in report["before"].values()), report["before"]
    assert report["after"] == report["before"]


class _Preparing:
    """Stands for a warm-up still running (structures.warmup.Warmup's attributes the studio reads)."""

    def __init__(self, cold: bool):
        self.cold = cold
        self.ready = threading.Event()


def test_the_status_line_says_the_solver_is_being_prepared(server, tmp_path, monkeypatch):
    """While the warm-up runs the status line says so (cold: "first start only"; warm: loading); a Run pressed
    meanwhile is scheduled, not waited for (the GUI callback returns at once, no run exists yet) and starts
    when the warm-up is ready; a Stop before that cancels it; once it is done, the usual line."""
    import threading

    from structures import warmup
    from tests.browser.conftest import wait_until
    from tests.conftest import recording_session

    def deferred_threads() -> list[threading.Thread]:
        return [t for t in threading.enumerate() if t.name == "tensegrity-deferred"]

    session = recording_session(server, tmp_path, presets.build("tbar"), None,  # a run that lasts (60000 steps)
                                {"duration": 60.0, "dt": 1e-3, "closed_loop": False})
    try:
        prep = _Preparing(cold=True)
        monkeypatch.setattr(warmup, "_current", prep)
        assert session.status_line() == "preparing the solver, first start only · Run starts when it is ready"
        prep.cold = False
        assert session.status_line() == "loading the solver · Run starts when it is ready"
        assert session.start()  # scheduled: nothing runs yet, and the line says the run waits
        assert session.live is None and session.deferred_start is not None
        assert session.status_line() == "loading the solver · the run starts when it is ready"
        prep.ready.set()  # the kernels are ready: the scheduled run starts by itself and moves
        wait_until(lambda: session.live is not None and session.live.steps > 0, what="the scheduled run to move")
        assert session.status_line().startswith("t = ")
        session.stop()
        assert session.status_line() == "idle: press Run"
        prep2 = _Preparing(cold=True)
        monkeypatch.setattr(warmup, "_current", prep2)
        assert session.start() and session.deferred_start is not None
        session.stop()  # Stop before the solver is ready: the scheduled run is cancelled
        prep2.ready.set()
        for t in deferred_threads():
            t.join(timeout=60)
        assert session.live is None and session.deferred_start is None
    finally:
        session.close()


def test_the_written_out_cluster_solve_matches_lapack():
    """The cluster solve (a Cholesky factorisation written out, for the compile time) agrees with LAPACK on
    symmetric positive definite systems of the clusters' sizes (1 to 69 bars), and gives NaN, not a wrong
    answer, for an indefinite one."""
    import numpy as np

    from structures.kernels import _solve

    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 9, 36, 69):
        B = rng.normal(size=(n, n))
        A = B @ B.T + n * np.eye(n)
        r = rng.normal(size=n)
        assert np.allclose(_solve(A, r), np.linalg.solve(A, r), rtol=1e-12, atol=1e-12), n
    assert np.isnan(_solve(np.array([[1.0, 2.0], [2.0, 1.0]]), np.ones(2))).all()  # eigenvalues 3, -1
