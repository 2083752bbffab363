"""The ``leaderid`` command: one entry point, subcommands registered by each room of the project.

Each module below has ``register(subparsers)``; heavy imports happen inside the handlers, so
``leaderid --help`` stays quick.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Order is the order of the help text. A module that is absent is skipped.
COMMAND_MODULES = (
    "sim.cli",
    "training.cli",
    "training.cli_adversary",
    "training.observe",
    "training.sweep",
    "training.render.commands",
    "app.commands",
    "app.researcher.commands",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="leaderid", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError) as exc:
        # Convention of the project: bad input raises ValueError (or a subclass) with a message
        # that says what was wrong and how to fix it; the CLI prints it without a traceback.
        print(f"leaderid {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
