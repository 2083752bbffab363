"""Reading the documentation the way the docs tests check it.

The conventions a page follows (and these helpers enforce):

- A fenced block in ``bash``, ``sh``, ``shell`` or ``console`` holds shell commands: every
  ``leaderid ...`` command in it (after ``&&``, ``;``, ``|``, a ``$ `` prompt, across ``\\``
  line continuations) must be a command of the CLI tree and use only flags that command has.
- Inline code that starts with ``leaderid `` is a command as well and is checked the same way.
  A word in capitals (``COMMAND``, ``FILE``) is a placeholder: the check of the path stops there.
- A fenced ``toml`` block is (part of) a study file: every key in it must be a study-file key, and
  the block, laid over the bundled default study, must load (a block that names controllers of
  the reader's own, which cannot load here, is checked for its keys only). A TOML block that is
  another file says so with its title: ```` ```toml title="pyproject.toml" ```` or a sweep file
  (a title with ``sweep`` in it).
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SHELL = {"bash", "sh", "shell", "console"}
_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>```+|~~~+)[ \t]*(?P<info>[^\n]*)$")
_INLINE = re.compile(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)")


@dataclass(frozen=True)
class Block:
    """A fenced block: its language, the rest of its info string, its text and first line."""

    page: str
    line: int
    language: str
    info: str
    text: str


def doc_files() -> list[Path]:
    """Every page of the site and the README."""
    return sorted((ROOT / "docs").rglob("*.md")) + [ROOT / "README.md"]


def blocks(path: Path) -> Iterator[Block]:
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    name = str(path.relative_to(ROOT))
    while i < len(lines):
        match = _FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        fence, indent = match["fence"], len(match["indent"])
        info = match["info"].strip()
        language, _, rest = info.partition(" ")
        body = []
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith(fence):
            body.append(lines[j][indent:] if lines[j][:indent].strip() == "" else lines[j])
            j += 1
        yield Block(name, i + 1, language.strip("{}.").lower(), rest, "\n".join(body))
        i = j + 1


def prose(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, text) of every line outside fenced blocks."""
    inside: str | None = None
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        match = _FENCE.match(line)
        if match:
            if inside is None:
                inside = match["fence"]
            elif line.strip().startswith(inside):
                inside = None
            continue
        if inside is None:
            yield number, line


def inline_commands(path: Path) -> Iterator[tuple[int, str]]:
    for number, line in prose(path):
        for match in _INLINE.finditer(line):
            text = match.group(2).strip()
            if text.startswith("leaderid "):
                yield number, text


def shell_commands(text: str) -> Iterator[str]:
    """Each ``leaderid`` command of a shell block (one string of words each)."""
    joined = re.sub(r"\\\n", " ", text)
    for line in joined.splitlines():
        line = line.strip()
        if line.startswith("$ "):
            line = line[2:]
        if not line or line.startswith("#"):
            continue
        line = re.sub(r"\s#\s.*$", "", line)  # a trailing comment
        for part in re.split(r"&&|\|\||;|\|(?!\|)", line):
            words = _unwrap(part.strip().split())
            if words and words[0] == "leaderid":
                yield " ".join(words)


# Commands that run another command: ``sudo -u leaderid leaderid serve``, ``nice -n 10 leaderid ...``.
WRAPPERS = {"sudo", "nice", "time", "exec", "env", "timeout"}
_WITH_VALUE = {"-u", "-n", "-g"}


def _unwrap(words: list[str]) -> list[str]:
    while words:
        if re.match(r"^[A-Za-z_][A-Za-z0-9_]*=", words[0]):  # VAR=value before the command
            words = words[1:]
        elif words[0] in WRAPPERS:
            words = words[1:]
            while words and (words[0].startswith("-") or words[0][:1].isdigit()):
                words = words[2:] if words[0] in _WITH_VALUE else words[1:]
        else:
            return words
    return words


def words_of(command: str) -> list[str]:
    try:
        return shlex.split(command)
    except ValueError:
        return command.split()
