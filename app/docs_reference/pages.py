"""The generated reference pages: which file each is, how to write them all and how to tell which
committed page is stale."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from app.docs_reference import (
    api_page,
    cli_page,
    exports_page,
    python_page,
    settings_page,
    study_page,
)
from app.docs_reference.markdown import GENERATED

__all__ = ["PAGES", "REFERENCE_DIR", "render_all", "stale_pages", "write_all"]

REFERENCE_DIR = Path("docs") / "reference"

# File name under docs/reference/ -> (title, what it lists, renderer); the index lists them in this
# order. The CLI page's renderer is given the CLI module (see render_all); the others take nothing.
PAGES: dict[str, tuple[str, str, Callable[[], str]]] = {
    "cli.md": ("Command line", "every `leaderid` command and flag", cli_page.render),
    "study-file.md": ("Study file", "every study-file key, its bounds and the error a bad value gets",
                      study_page.render),
    "settings.md": ("Settings", "every setting and its environment variable", settings_page.render),
    "exports.md": ("Export files", "every export file and column (the data dictionary)",
                   exports_page.render),
    "participant-api.md": ("Participant API", "the participant JSON API (OpenAPI)", api_page.render),
    "python-sim.md": ("Python API: sim", "the simulator's modules, from their docstrings",
                      python_page.render),
}


def _index() -> str:
    lines = [GENERATED, "# Reference\n",
             "Generated from the code by `leaderid docs reference`, never edited by hand: a test "
             "fails when a committed page differs from what the code generates, and "
             "`leaderid docs reference --check` names the stale page.\n"]
    lines += [f"- [{title}]({name}): {what}." for name, (title, what, _) in PAGES.items()]
    return "\n".join(lines) + "\n"


def render_all(cli: ModuleType) -> dict[str, str]:
    """File name to text of every generated page (the index included), each ending in one newline.
    ``cli`` is ``app.cli``, handed in by the caller: that module registers the command that calls
    this, so importing it here would close an import circle."""
    out = {"index.md": _index()}
    for name, (_, _, render) in PAGES.items():
        text = render(cli) if render is cli_page.render else render()
        out[name] = text.rstrip("\n") + "\n"
    return out


def write_all(root: Path, cli: ModuleType) -> list[Path]:
    folder = root / REFERENCE_DIR
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in render_all(cli).items():
        path = folder / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
            written.append(path)
    return written


def stale_pages(root: Path, cli: ModuleType) -> list[str]:
    """Pages (relative paths) missing or different from what the code generates."""
    folder = root / REFERENCE_DIR
    return [str(REFERENCE_DIR / name) for name, text in render_all(cli).items()
            if not (folder / name).is_file() or (folder / name).read_text(encoding="utf-8") != text]
