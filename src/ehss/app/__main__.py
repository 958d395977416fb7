"""``python -m ehss.app [--problem FILE] [--port N] [--host H]``: the same as ``ehss app``."""

from __future__ import annotations

import argparse
import sys

from .command import add_parser


def main(argv=None) -> int:
    parser = add_parser(argparse.ArgumentParser().add_subparsers())
    parser.prog = "python -m ehss.app"
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:  # a bad problem file, a port in use
        print(f"ehss app: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
