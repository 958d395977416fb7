"""``ehss list``: the experiments of :data:`ehss.experiments.REGISTRY`."""

from __future__ import annotations

NAME = "list"


def add_parser(subparsers):
    return subparsers.add_parser(
        NAME, help="list the experiments with paper reference and run time"
    )


def run(args) -> int:
    from ..experiments import REGISTRY

    print(f"{'key':<13} {'paper':<22} {'expected':>9}  title")
    for key, spec in REGISTRY.items():
        print(f"{key:<13} {spec.paper_ref:<22} {spec.expected_time_s:>8.0f}s  {spec.title}")
    return 0
