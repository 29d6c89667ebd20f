"""The first run, in real Chromium: a studio started on an empty numba cache (a clean clone) says in its
status line that it is preparing the solver, a Run pressed meanwhile waits for it and then moves the
structure, and the note goes away once the solver is ready. The studio runs in its own process, since the
kernels this test process already compiled would be warm."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from .conftest import HANG_MS, HANG_S, VIEWPORT, Tab, close_notifications, wait_until

pytestmark = [pytest.mark.browser]

#: a studio (software-rendering friendly scene, free port) in a fresh process: prints its address and
#: serves until its stdin closes
SERVE = """
import sys
from studio.app import Studio
app = Studio(port=0, workspace=sys.argv[1], light=True)
print(app.url, flush=True)
sys.stdin.read()
app.stop()
"""

PREPARING = "preparing the solver, first start only"


def _status(page) -> str:
    """The page's text (the status line is a markdown block of the Simulation folder)."""
    return page.inner_text("body")


def test_a_cold_studio_prepares_the_solver_then_runs(browser, tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}  # empty: nothing compiled yet
    proc = subprocess.Popen([sys.executable, "-c", SERVE, str(tmp_path / "workspace")], env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    context = browser.new_context(viewport=VIEWPORT)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:"), proc.stderr.read() if proc.poll() is not None else url
        page = context.new_page()
        page.goto(url)
        page.wait_for_function("() => !!(window.__viserMutable && window.__viserMutable.nodeRefFromName"
                               " && window.__viserMutable.nodeRefFromName['/design/nodes'])", timeout=HANG_MS)
        page.get_by_text(PREPARING, exact=False).first.wait_for(timeout=HANG_MS)
        close_notifications(page)
        tab = Tab(page, None, -1)  # the page side only: the session lives in the other process
        before = tab.node_positions()

        tab.button("Run (restart)").click()  # while the solver is still being prepared
        wait_until(lambda: PREPARING not in _status(page), timeout=HANG_S, what="the solver to be ready")
        moved = wait_until(lambda: np.abs(tab.node_positions() - before).max() > 1e-3,
                           what="the run to move the structure")
        assert moved
        # the status line follows at its refresh rate: the run's own line ("t = ..."), never a crash
        text = wait_until(lambda: (lambda t: t if "t = " in t else None)(_status(page)), what="the run's status")
        assert "idle: press Run" not in text and "crashed" not in text, text
    finally:
        context.close()
        proc.stdin.close()
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
