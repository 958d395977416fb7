"""The experiment kinds: one module each (its run and its report section), one line each here.

A module registers itself with :func:`ehss.experiments.handlers.register_kind`; its
``order`` sets when it runs and where its section appears in the report.
"""

from . import (
    adaptation,  # noqa: F401
    beyond,  # noqa: F401
    chattering,  # noqa: F401
    landscape,  # noqa: F401
    pareto,  # noqa: F401
    response,  # noqa: F401
    robust_tuning,  # noqa: F401
    robustness,  # noqa: F401
    spool_dynamics,  # noqa: F401
    table2,  # noqa: F401
)
