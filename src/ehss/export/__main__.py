"""``python -m ehss.export ...``: the ``ehss export`` command (see :mod:`ehss.export.command`)."""

from __future__ import annotations

import sys

from .command import main

sys.exit(main())
