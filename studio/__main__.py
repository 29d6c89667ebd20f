"""``python -m studio ...`` runs the ``tensegrity`` command line."""

from studio.cli import main

raise SystemExit(main())
