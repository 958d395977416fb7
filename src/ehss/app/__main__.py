"""``python -m ehss.app [--problem FILE] [--port N] [--host H]``: the same as ``ehss app``."""

from __future__ import annotations

import argparse
import sys

from .command import add_parser


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ehss")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["app", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"ehss app: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
