"""The first run on a clean clone: numba compiling the kernels (empty cache) against loading them (warm).

Run:  python benchmarks/bench_coldstart.py [--repeat R] [--package DIR] [--skip-studio]
Every figure comes from a fresh interpreter with its own ``NUMBA_CACHE_DIR`` (empty for "cold", filled by the
cold run for "warm"); wall time and CPU time (user + system) of the child, s. CPU time is the steadier
figure on a shared machine.

1. ``tensegrity simulate`` of ``assets/tbar_free.json`` (free response) and ``assets/t2d1_deploy.json``
   (closed loop), cold then warm. Target: cold within 5 s of warm.
2. Each kernel's own compile time (exclusive of its callees), from numba's compile events during
   :func:`structures.warmup.warm_up` on an empty cache.
3. The studio (Session API, the default design: the stowed arm and its deployment objective): time from
   pressing Run to first motion (the first computed step past t = 0) on an empty cache, (a) Run pressed 20 s
   after the studio started (its warm-up done), (b) Run pressed at once (it waits for the warm-up), (c) no
   warm-up at all (how the studio was before). Target: (a) within 2 s.

``--package DIR`` puts DIR first on PYTHONPATH (a copy of ``structures/`` from another commit, for a
before/after comparison of parts 1 and 2; the studio part needs this tree's studio).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"

#: what ``tensegrity simulate`` does, minus printing (works with any copy of the package)
SIMULATE = """
import sys
from structures.formats import load_scenario
from structures.simulate import simulate
sc = load_scenario(sys.argv[1])
simulate(sc.structure, **sc.simulate_kwargs())
"""

#: numba's compile events during the warm-up: exclusive seconds per compiled function, as JSON
KERNEL_TIMES = """
import json, time
from numba.core import event

stack, own = [], {}

class Timer(event.Listener):
    def on_start(self, ev):
        f = ev.data["dispatcher"].py_func
        stack.append([f"{f.__module__}.{f.__qualname__}", time.perf_counter(), 0.0])

    def on_end(self, ev):
        name, t0, inner = stack.pop()
        dt = time.perf_counter() - t0
        if stack:
            stack[-1][2] += dt
        own[name] = own.get(name, 0.0) + dt - inner

event.register("numba:compile", Timer())
from structures import warmup
total = warmup.warm_up()
print(json.dumps({"total": total, "own": own}))
"""

#: the studio's first Run: seconds from Run to the first computed step, as JSON
STUDIO = """
import json, sys, time
mode, workspace = sys.argv[1], sys.argv[2]
t_start = time.perf_counter()
from studio.session import Session
if mode != "none":
    from studio.app import Studio
    app = Studio(port=0, workspace=workspace, light=True)
    scene = app.server.scene
else:
    import viser
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    scene = server.scene
session = Session(scene, workspace)
if mode == "after20":
    time.sleep(max(0.0, 20.0 - (time.perf_counter() - t_start)))
ready = None
from structures import warmup
w = warmup.current()
t_run = time.perf_counter()
session.start()
while session.computed_t() <= 0.0 and session.computing:
    time.sleep(0.005)
first = time.perf_counter() - t_run
print(json.dumps({"first_motion_s": first, "status": session.sim_status,
                  "warmup_s": None if w is None else w.seconds, "cold": None if w is None else w.cold}))
session.close()
(app.stop() if mode != "none" else server.stop())
"""


def child(script: str, args: list[str], cache: Path, package: Path | None) -> tuple[float, float, str]:
    """(wall s, CPU s, stdout) of ``script`` in a fresh interpreter with numba's cache in ``cache``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    if package is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(package), str(ROOT)])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", script, *args], env=env, cwd=cache.parent, capture_output=True,
                         text=True, timeout=1200)  # not ROOT: with -c the working folder comes first on sys.path
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        raise SystemExit(out.stderr[-3000:])
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, out.stdout


def _json_line(out: str) -> dict:
    """The JSON object a child printed (other lines, e.g. viser's, ignored)."""
    return json.loads(next(line for line in out.splitlines() if line.startswith("{")))


def bench_cli(repeat: int, package: Path | None) -> None:
    print("1. simulate, cold (empty cache) and warm, wall / CPU s")
    for name in ("tbar_free", "t2d1_deploy"):
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                cold = child(SIMULATE, [str(ASSETS / f"{name}.json")], Path(tmp), package)
                warm = child(SIMULATE, [str(ASSETS / f"{name}.json")], Path(tmp), package)
            print(f"   {name:12s} cold {cold[0]:6.2f} / {cold[1]:6.2f}   warm {warm[0]:5.2f} / {warm[1]:5.2f}"
                  f"   cold - warm {cold[0] - warm[0]:5.2f} / {cold[1] - warm[1]:5.2f}")


def bench_kernels(package: Path | None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        _, cpu, out = child(KERNEL_TIMES, [], Path(tmp), package)
    r = _json_line(out)
    print(f"2. compile of the warm-up on an empty cache: {r['total']:.2f} s wall ({cpu:.2f} s CPU with imports);"
          " own compile time per function, s")
    own = r["own"]
    ours = sorted(((v, k) for k, v in own.items() if k.startswith("structures.")), reverse=True)
    for v, k in ours:
        print(f"   {k.removeprefix('structures.kernels.'):22s} {v:5.2f}")
    rest = sum(v for k, v in own.items() if not k.startswith("structures."))
    print(f"   {'(numba library code)':22s} {rest:5.2f}   over {len(own) - len(ours)} functions")


def bench_studio(repeat: int) -> None:
    print("3. studio, Run -> first motion on an empty cache, s")
    for mode, what in (("after20", "Run 20 s after start"), ("atonce", "Run at once (waits for warm-up)"),
                       ("none", "no warm-up (before)")):
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                _, _, out = child(STUDIO, [mode, str(Path(tmp) / "ws")], Path(tmp) / "cache", None)
            r = _json_line(out)
            warm = "" if r["warmup_s"] is None else f"   (warm-up {r['warmup_s']:.2f} s, cold {r['cold']})"
            print(f"   {what:34s} {r['first_motion_s']:6.2f}   {r['status']}{warm}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--package", type=Path, help="a directory holding another copy of structures/")
    ap.add_argument("--skip-studio", action="store_true")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    bench_cli(a.repeat, a.package)
    bench_kernels(a.package)
    if not a.skip_studio:
        bench_studio(a.repeat)


if __name__ == "__main__":
    main()
