"""``python -m studio`` serves the studio (``tensegrity studio``); ``python -m studio COMMAND ...`` runs any
other ``tensegrity`` command (every subcommand the parser has)."""

import argparse
import sys

from studio.cli import build_parser, main


def _commands() -> set[str]:
    """The ``tensegrity`` subcommands, read from the parser (one list: a new command needs no edit here)."""
    actions = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return {name for a in actions for name in a.choices} | {"-h", "--help"}


if len(sys.argv) > 1 and sys.argv[1] in _commands():
    raise SystemExit(main())
raise SystemExit(main(["studio", *sys.argv[1:]]))
