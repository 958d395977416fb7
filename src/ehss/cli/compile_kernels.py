"""``ehss compile``: compile every numba kernel into the on-disk cache now."""

from __future__ import annotations

NAME = "compile"


def add_parser(subparsers):
    co = subparsers.add_parser(
        NAME,
        help="compile every numba kernel now (else the first run pays, about 130 s on two cores)",
        description="Compile every kernel into numba's on-disk cache (or load it from there); "
        "prints the seconds each took. For an image build or right after pip install.",
    )
    co.add_argument("--quiet", action="store_true", help="print nothing")
    return co


def run(args) -> int:
    from ..warmup import main as warm_up_main

    return warm_up_main(["--quiet"] if args.quiet else [])
