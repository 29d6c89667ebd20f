"""`tensegrity studio --port/--host` (issue 8, item 5): a busy port is refused in one line instead of viser
silently taking the next free one; port 0 still picks a free port; a host that is not this machine's is
refused instead of viser trying ports forever; a host beyond loopback is served with a warning."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import pytest

from structures.model import StructureError
from studio import access
from studio.cli import main


def _busy_port() -> socket.socket:
    """A socket listening on a free loopback port (the caller closes it)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


def _main_in_thread(argv: list[str], timeout: float = 60.0) -> int:
    """``main(argv)``'s exit status; fails (rather than hangs) if it serves instead of returning."""
    out: list[int] = []
    t = threading.Thread(target=lambda: out.append(main(argv)), daemon=True)
    t.start()
    t.join(timeout)
    assert out, f"main({argv}) did not return within {timeout:g} s: it is serving instead of refusing"
    return out[0]


def test_a_busy_port_is_refused_in_one_line(tmp_path, capsys):
    with _busy_port() as s:
        port = s.getsockname()[1]
        assert _main_in_thread(["studio", "--port", str(port), "--workspace", str(tmp_path)]) == 2
    cap = capsys.readouterr()
    assert cap.err == (f"tensegrity: error: port {port} is in use (another studio?); choose another with "
                       "--port, or --port 0 for a free one\n")
    assert "Tensegrity Studio: open" not in cap.out


def test_a_port_taken_after_the_check_is_refused_too(tmp_path, monkeypatch):
    """The race: the port is free when checked and taken when viser binds; viser's next-port fallback must
    not win."""
    from studio.app import Studio

    monkeypatch.setattr(access, "check_bindable", lambda host, port: None)
    with _busy_port() as s:
        port = s.getsockname()[1]
        with pytest.raises(StructureError, match=f"^port {port} is in use"):
            Studio(port=port, workspace=tmp_path, light=True)


def test_port_zero_picks_a_free_port(tmp_path):
    from studio.app import Studio

    app = Studio(port=0, workspace=tmp_path, light=True)
    try:
        assert app.port != 0
        with socket.create_connection(("127.0.0.1", app.port), timeout=5):
            pass
    finally:
        app.stop()


def test_a_host_of_another_machine_is_refused(tmp_path, capsys):
    # 192.0.2.1 is TEST-NET-1 (RFC 5737): never an address of this machine; viser would try ports forever
    assert _main_in_thread(["studio", "--host", "192.0.2.1", "--port", "0", "--workspace", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tensegrity: error: cannot listen on 192.0.2.1:0 (") and err.count("\n") == 1
    assert main(["studio", "--host", "no-such-host.invalid", "--port", "0"]) == 2
    assert capsys.readouterr().err.startswith("tensegrity: error: --host: cannot listen on 'no-such-host.invalid'")


def test_beyond_loopback_it_warns_and_prints_the_tokened_address(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "studio", "--host", "0.0.0.0", "--port", "0",
                             "--workspace", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "Tensegrity Studio: open" in line:
                break
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    text = "".join(lines)
    assert "warning: listening on 0.0.0.0, the studio is reachable from the network" in text, text
    assert "the token in its address still guards it" in text
    (url_line,) = [ln for ln in lines if "Tensegrity Studio: open" in ln]
    assert "http://127.0.0.1:" in url_line and "/?token=" in url_line
    assert not any("http://" in ln and "token=" not in ln for ln in lines), text  # no token-less address
