"""``python -m pinadapt``: the same as the ``pinadapt`` command."""

from .cli import main

raise SystemExit(main())
