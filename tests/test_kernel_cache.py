"""Compiled kernels never stay stale after an edit.

numba's ``cache=True`` drops a function's cached machine code when the function's OWN source file changes,
not when a callee in another module does: a cached RK4 loop in one file kept its old copy of a string law
edited in another. So every compiled function lives in ``structures/kernels.py`` (editing any kernel
invalidates them all), which the first test holds; the second edits the string law in a scratch copy of the
package and sees the change in an RK4 run that reuses the cache of the run before.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import structures

PACKAGE = Path(structures.__file__).parent

#: a short RK4 run of the T-bar set moving (strings taut), printing the final node matrix as JSON
RUN = """
import json, sys
import numpy as np
import structures
assert structures.__file__.startswith(sys.argv[1]), structures.__file__
from structures import presets
from structures.dynamics import Dynamics
from structures.integrate import project_state, rk4
s = presets.build("tbar")
dyn = Dynamics(s)
N, Nd, _ = project_state(dyn, s.N, np.random.default_rng(0).normal(size=(3, s.n)))
print(json.dumps(rk4(dyn, N, Nd, 1e-3, 50, out_every=50).N.tolist()))
"""

LAW = "return L - rho, k * (1.0 - rho / L) + z * sd / ss"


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


def run_rk4(root: Path, cache: Path) -> list:
    """The final N of :data:`RUN` with the package copy under ``root`` and numba's cache in ``cache``."""
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", RUN, str(root)], cwd=root, env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_an_edited_string_law_reaches_a_cached_rk4_run(tmp_path):
    """Scale Eq. A.2 by 2 in a scratch copy after a run filled the cache: the next run (same cache) changes,
    and equals a run with a cold cache."""
    root = tmp_path / "pkg"
    shutil.copytree(PACKAGE, root / "structures", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    before = run_rk4(root, cache)
    assert any(cache.rglob("*.nbi")), "the first run left no cache to be stale"
    kernels = root / "structures" / "kernels.py"
    source = kernels.read_text(encoding="utf-8")
    assert source.count(LAW) == 1, "the string law moved: update LAW"
    kernels.write_text(source.replace(LAW, LAW.replace("k * (1.0", "2.0 * (k * (1.0") + ")"), encoding="utf-8")
    after = run_rk4(root, cache)
    assert after != before
    assert after == run_rk4(root, tmp_path / "cold")
