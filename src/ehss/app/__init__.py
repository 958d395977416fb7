"""``ehss app``: an interactive page (a Bokeh server) to simulate, score and tune a problem.

:mod:`ehss.app.engine` computes (no web code), :mod:`ehss.app.worker` runs the computations
in processes of their own, :mod:`ehss.app.page` builds the page and :mod:`ehss.app.server`
serves it; :mod:`ehss.app.command` is the ``ehss app`` sub-command and
:mod:`ehss.app.browser` drives the page from a headless Chromium (tests, benchmark). See
docs/app.md.
"""
