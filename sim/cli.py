"""``leaderid sim ...`` subcommands."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="simulator tools")
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    sim_sub.required = True
    bench = sim_sub.add_parser("bench", help="batched step vs a per-agent Python loop, timed in the same run")
    bench.add_argument("--json", action="store_true", help="print JSON instead of a markdown table")
    bench.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    from sim.bench import main

    main(as_json=args.json)
    return 0
