"""The Bokeh server of ``ehss app``: one evaluation worker shared by every open page.

Bokeh rather than Panel: the page needs sliders, text fields, a few plots and server
callbacks, which Bokeh has; Panel would add its own layer (and dependencies) on top of the
same Bokeh server without anything this page uses, and a thinner stack is a shorter path
from a slider move to a redrawn plot (docs/app.md, section 'Why Bokeh').
"""

from __future__ import annotations

import sys

from .engine import Engine
from .worker import Evaluator

__all__ = ["make_server", "serve", "DEFAULT_PROBLEM"]

#: The page's problem without --problem: the paper's Table 2 problem (the same as
#: examples/table2.toml), from the commented example of ``ehss tune --example``.
DEFAULT_PROBLEM = "the example of `ehss tune --example` (docs/tuning.md)"


def default_problem():
    import tomllib

    from ..tuning import EXAMPLE, problem_from_dict

    return problem_from_dict(tomllib.loads(EXAMPLE), source=DEFAULT_PROBLEM)


def make_server(problem, *, host: str = "127.0.0.1", port: int = 8050, refine: int = 1,
                out_dir: str = "ehss-app"):  # fmt: skip
    """A bokeh ``Server`` serving the page of ``problem`` at ``http://host:port/`` (not
    started). Returns ``(server, evaluator)``; close the evaluator after the server stops."""
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import Server

    from .page import Page

    engine = Engine(problem, refine=refine)
    workers = []  # the evaluator, started once the port is bound

    def make_document(doc):
        page = Page(doc, engine, workers[0], out_dir=out_dir)
        doc.on_session_destroyed(lambda ctx: page.close())

    # a page bound to this machine only accepts its own origins; one bound elsewhere on
    # purpose (--host) is opened under whatever name the network gives the machine
    local = host in ("127.0.0.1", "localhost")
    origins = [f"127.0.0.1:{port}", f"localhost:{port}"] if local else ["*"]
    server = Server(
        {"/": Application(FunctionHandler(make_document))}, address=host, port=port,
        allow_websocket_origin=origins, num_procs=1,
    )  # fmt: skip
    evaluator = Evaluator(engine)
    evaluator.submit(engine.initial_state())  # the worker loads its kernels now
    workers.append(evaluator)
    return server, evaluator


def serve(problem, *, host: str = "127.0.0.1", port: int = 8050, refine: int = 1,
          out_dir: str = "ehss-app", log=print) -> int:  # fmt: skip
    """Serve until interrupted (Ctrl-C); returns 0."""
    server, evaluator = make_server(problem, host=host, port=port, refine=refine,
                                    out_dir=out_dir)  # fmt: skip
    import signal

    def stop(*_):  # SIGTERM stops like Ctrl-C: the worker processes end with the server
        server.io_loop.add_callback_from_signal(server.io_loop.stop)

    signal.signal(signal.SIGTERM, stop)
    server.start()
    log(f"ehss app: serving {problem.source} at http://{host}:{port}/ (Ctrl-C stops)")
    sys.stdout.flush()
    try:
        server.io_loop.start()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        evaluator.close()
    return 0
