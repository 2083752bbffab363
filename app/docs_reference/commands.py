"""``leaderid docs reference``: write (or ``--check``) the generated reference pages; app/cli.py
declares the tree."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path


def reference_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Write docs/reference/*.md from the code: the CLI tree, the study-file keys, the "
                     "settings, the export columns, the participant API and sim's Python API. "
                     "With --check, write nothing and exit 1 naming every page that differs.")
    p.add_argument("--root", default=".", metavar="DIR",
                   help="repository root that holds docs/ (default: the current folder)")
    p.add_argument("--check", action="store_true",
                   help="compare the committed pages with the code's; exit 1 and name the stale ones")


def reference(args: argparse.Namespace) -> int:
    from app.docs_reference.pages import stale_pages, write_all

    # The CLI page documents the tree that registers this very command: the module is looked up
    # at run time (it is loaded, it is running this handler) rather than imported, which would
    # make app.cli and this module import each other.
    cli = importlib.import_module("app.cli")
    root = Path(args.root)
    if not (root / "mkdocs.yml").is_file():
        raise ValueError(f"{root.resolve()} holds no mkdocs.yml: run this in the repository root or "
                         f"pass --root DIR")
    if args.check:
        stale = stale_pages(root, cli)
        for page in stale:
            print(f"stale: {page} differs from what the code generates; run `leaderid docs reference`")
        if not stale:
            print("every generated reference page is up to date")
        return 1 if stale else 0
    written = write_all(root, cli)
    for path in written:
        print(f"wrote {path}")
    if not written:
        print("every generated reference page was already up to date")
    return 0
