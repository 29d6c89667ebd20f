"""`tensegrity studio`: user mistakes are one line and exit 2; the server starts on 127.0.0.1."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

from studio.cli import main


def test_bad_port_and_missing_file(capsys):
    assert main(["studio", "--port", "70000"]) == 2
    assert "--port: must be 0..65535, got 70000" in capsys.readouterr().err
    assert main(["studio", "/nonexistent/design.json", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "design.json: file not found" in err and "Traceback" not in err


def test_serves_on_loopback_and_prints_the_address(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "studio", "--port", str(port), "--workspace", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.time() + 60
        line = ""
        while time.time() < deadline:
            line = proc.stdout.readline()
            if "Tensegrity Studio: open" in line or not line:
                break
        assert f"http://127.0.0.1:{port}" in line
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_python_m_studio_runs_every_tensegrity_command():
    """``python -m studio COMMAND`` is ``tensegrity COMMAND`` for every subcommand (analyse was missing)."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-m", "studio", "analyse", "assets/tbar_free.json", "--json"],
                         capture_output=True, text=True, timeout=300, cwd=root)
    assert out.returncode == 0, out.stderr

    assert json.loads(out.stdout)["stability"]["verdict"] == "stable"
