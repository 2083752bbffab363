"""The simulator's ``leaderid`` commands (``sim bench``): arguments and handlers; app/cli.py declares the tree."""

from __future__ import annotations

import argparse


def bench_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of a markdown table")


def bench(args: argparse.Namespace) -> int:
    from sim.bench import main

    main(as_json=args.json)
    return 0
