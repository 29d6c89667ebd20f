"""Helpers shared by the command-line tests."""

from __future__ import annotations

from studio.cli import main


def run(capsys, *argv) -> tuple[int, str, str]:
    """Run ``tensegrity ARGV`` in-process: (exit status, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_user_error(code: int, err: str, *fragments: str) -> None:
    """A user mistake: exit 2, one ``tensegrity: error:`` line holding every fragment, no traceback."""
    assert code == 2
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("tensegrity: error: "), err
    for f in fragments:
        assert f in last, (f, last)
