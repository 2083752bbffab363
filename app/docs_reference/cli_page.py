"""``docs/reference/cli.md``: every command of the one CLI tree (``app/cli.py``), with its usage
line and every flag, read from the argparse parser that ``leaderid`` itself runs.

``command_options`` is what the docs tests check a page's ``leaderid ...`` lines against, so the
page and the check use one walk of the tree.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from types import ModuleType

from app.docs_reference.markdown import GENERATED, cell, code, table

__all__ = ["command_options", "find_parser", "render", "walk"]

# Usage lines are wrapped at a fixed width so that the page does not depend on the terminal.
WIDTH = 100


def walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
         ) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """(path, parser) of ``parser`` and of every sub-command below it, depth first."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from walk(child, (*path, name))


def find_parser(root: argparse.ArgumentParser, path: tuple[str, ...]) -> argparse.ArgumentParser | None:
    """The sub-parser of ``leaderid PATH``, or None when there is no such command."""
    parser = root
    for word in path:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or word not in subs[0].choices:
            return None
        parser = subs[0].choices[word]
    return parser


def command_options(parser: argparse.ArgumentParser) -> set[str]:
    """Every option string a command accepts (``--help`` included)."""
    return {s for action in parser._actions for s in action.option_strings}


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    if not action.help or action.help == argparse.SUPPRESS:
        return ""
    # argparse fills %(default)s and friends only when printing help; do the same here.
    return parser._get_formatter()._expand_help(action)


def _value(action: argparse.Action) -> str:
    if action.nargs == 0:
        return ""
    if action.choices is not None and not isinstance(action, argparse._SubParsersAction):
        return " \\| ".join(code(c) for c in action.choices)
    if action.metavar is not None:
        return code(action.metavar if isinstance(action.metavar, str) else " ".join(action.metavar))
    kind = getattr(action.type, "__name__", None) if action.type is not None else None
    # A private converter (``_batch``) says nothing to a reader; its argument's name does.
    return code(action.dest.upper() if not kind or kind.startswith(("_", "<")) else kind)


def _default(action: argparse.Action) -> str:
    if action.required:
        return "required"
    if action.nargs == 0 or action.default in (None, argparse.SUPPRESS) or action.default == []:
        return ""
    return code(repr(action.default) if not isinstance(action.default, str) else action.default)


def _usage(parser: argparse.ArgumentParser) -> str:
    formatter = argparse.HelpFormatter(parser.prog, width=WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups, prefix="")
    return formatter.format_help().strip()


def _section(path: str, help_text: str, parser: argparse.ArgumentParser, is_group: bool) -> str:
    out = [f"## `leaderid {path}`\n", cell(help_text) + "\n"]
    if parser.description:
        out.append(cell(parser.description) + "\n")
    out.append(f"```text\n{_usage(parser)}\n```\n")
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        name = ", ".join(code(s) for s in action.option_strings) or code(action.metavar or action.dest)
        rows.append([name, _value(action), _default(action), cell(_help(parser, action))])
    if rows:
        out.append(table(["Argument", "Value", "Default", "Meaning"], rows))
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if is_group and subs:
        names = ", ".join(f"[`{path} {n}`](#leaderid-{path.replace(' ', '-')}-{n})"
                          for n in subs[0].choices)
        out.append(f"Sub-commands: {names}.\n")
    return "\n".join(out)


def render(cli: ModuleType) -> str:
    """The page of the CLI module ``cli`` (``app.cli``: its TREE, Group and build_parser), passed in
    because that module imports the command that writes this page."""
    root = cli.build_parser()
    out = [GENERATED, "# Command line\n",
           "Every command of `leaderid`, in the order of `leaderid --help`, with its usage line and "
           "every argument (`leaderid COMMAND --help` prints the same). Bad input stops with a "
           "message that says what was wrong, and exit status 2.\n"]
    for entry in cli.TREE:
        parser = find_parser(root, tuple(entry.path.split()))
        assert parser is not None, entry.path
        out.append(_section(entry.path, entry.help, parser, isinstance(entry, cli.Group)))
    return "\n".join(out)
