"""The ``leaderid`` command tree is declared once, in app/cli.py's TREE, and every leaf runs something."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from app import cli

ROOT = Path(__file__).resolve().parents[1]


def _walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(path, parser, its sub-command action or None) for the parser and every sub-command below it."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    yield path, parser, subs[0] if subs else None
    for action in subs:
        for name, child in action.choices.items():
            yield from _walk(child, (*path, name))


def test_every_leaf_has_a_handler_and_every_group_needs_a_subcommand():
    for path, parser, sub in _walk(cli.build_parser()):
        if sub is None:
            assert callable(parser.get_default("func")), f"`leaderid {' '.join(path)}` has no handler"
        else:
            assert sub.required, f"`leaderid {' '.join(path)}` runs without a sub-command"
            assert sub.choices, f"the group `leaderid {' '.join(path)}` holds no command"
            assert parser.get_default("func") is None, f"the group `{' '.join(path)}` has a handler"


def test_the_parser_is_exactly_the_declared_tree():
    built = [" ".join(path) for path, _, _ in _walk(cli.build_parser()) if path]
    declared = [entry.path for entry in cli.TREE]
    assert len(declared) == len(set(declared)), "a command path is declared twice"
    assert sorted(built) == sorted(declared)
    for entry in cli.TREE:  # each room keeps its commands in its commands module
        for fn in (entry.arguments, getattr(entry, "handler", None)):
            if fn is not None:
                assert ".commands" in f".{fn.__module__}", f"{entry.path}: {fn.__module__}.{fn.__name__}"


def test_help_lists_every_top_level_command(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    top = [entry.path for entry in cli.TREE if " " not in entry.path]
    assert len(top) >= 15
    listed = re.findall(r"^ {2,4}([a-z][a-z-]*)(?: {2,}|$)", out.split("COMMAND\n", 1)[1], re.M)
    assert listed == top, out


def test_no_module_but_app_cli_registers_commands():
    offenders = []
    for folder in ("app", "sim", "training", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path == ROOT / "app" / "cli.py":
                continue
            text = path.read_text()
            if "add_subparsers(" in text or ".add_parser(" in text:
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == [], f"only app/cli.py builds the command tree; also found in {offenders}"


def test_main_prints_bad_input_and_interrupts_without_a_traceback(monkeypatch, capsys):
    def bad(args: argparse.Namespace) -> int:
        raise ValueError("--size must be positive")

    def missing(args: argparse.Namespace) -> int:
        raise FileNotFoundError("no such run folder")

    def interrupted(args: argparse.Namespace) -> int:
        raise KeyboardInterrupt

    def nothing(p: argparse.ArgumentParser) -> None:
        pass

    monkeypatch.setattr(cli, "TREE", (cli.Group("demo", "a group", "DEMO_COMMAND"),
                                      cli.Command("demo bad", "raises ValueError", nothing, bad),
                                      cli.Command("missing", "raises FileNotFoundError", nothing, missing),
                                      cli.Command("interrupted", "raises KeyboardInterrupt", nothing, interrupted)))
    assert cli.main(["demo", "bad"]) == 2
    assert capsys.readouterr().err == "leaderid demo: error: --size must be positive\n"
    assert cli.main(["missing"]) == 2
    assert capsys.readouterr().err == "leaderid missing: error: no such run folder\n"
    assert cli.main(["interrupted"]) == 130
    assert capsys.readouterr().err == "interrupted\n"
