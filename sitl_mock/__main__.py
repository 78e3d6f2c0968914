"""``python -m sitl_mock``: the ``sitl-mock`` command."""

from .cli import main

raise SystemExit(main())
