"""``python -m ehss ...``: the ``ehss`` command."""

from .cli import main

raise SystemExit(main())
