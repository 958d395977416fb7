"""Figures and the self-contained report.

:mod:`.figures`
    One 150 dpi PNG per plot function (matplotlib's Agg canvas, never pyplot).
:mod:`.response_csv`
    The time responses of several runs side by side as CSV.
:mod:`.markdown`
    The markdown subset of the report bodies, rendered to HTML.
:mod:`.page`
    ``report.md`` and a self-contained ``report.html`` (figures as data URIs); see
    ``scripts/check_report.py`` for the headless-browser check.
"""

from .figures import (
    DPI,
    PAPER_OPTIMUM,
    plot_bound,
    plot_control_zoom,
    plot_convergence,
    plot_estimates,
    plot_landscape,
    plot_response,
)
from .markdown import markdown_to_html
from .page import write_report
from .response_csv import write_response_csv

__all__ = [
    "DPI",
    "PAPER_OPTIMUM",
    "plot_bound",
    "plot_control_zoom",
    "plot_convergence",
    "plot_estimates",
    "plot_landscape",
    "plot_response",
    "markdown_to_html",
    "write_report",
    "write_response_csv",
]
