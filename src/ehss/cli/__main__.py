"""``python -m ehss.cli ...``: the ``ehss`` command."""

from . import main

raise SystemExit(main())
