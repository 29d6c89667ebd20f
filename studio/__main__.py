"""``python -m studio`` serves the studio (``tensegrity studio``); ``python -m studio COMMAND ...`` runs any
other ``tensegrity`` command."""

import sys

from studio.cli import main

COMMANDS = {"preset", "info", "simulate", "check", "export", "studio", "-h", "--help"}

if len(sys.argv) > 1 and sys.argv[1] in COMMANDS:
    raise SystemExit(main())
raise SystemExit(main(["studio", *sys.argv[1:]]))
