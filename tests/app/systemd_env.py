"""What a systemd unit's ``EnvironmentFile=`` makes of a file, for the tests that load
``deploy/leaderid.env.example`` the way ``deploy/leaderid.service`` does.

The rules are those of systemd.exec(5) ("EnvironmentFile="), as systemd's env-file parser applies
them, character by character:

- a line whose first non-blank character is ``#`` or ``;`` is a comment (a backslash at its end
  carries the comment on to the next line); a line without ``=`` is ignored;
- blanks around the name and before the value are dropped; a bare value keeps its inner blanks,
  loses its trailing ones, and a ``#`` inside it is part of it (there are no trailing comments);
  a backslash keeps the next character, and a backslash at the end of the line joins the next one;
- ``'…'`` is taken verbatim, across lines if need be; ``"…"`` loses its quotes, and a backslash
  in it keeps one of ``" \\ ` $`` (any other character keeps the backslash too);
- after a closing quote the value goes on (``"a"b`` is ``ab``); the last assignment of a name
  wins; names that are not valid variable names are ignored, as systemd ignores them.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["parse_environment_file", "read_environment_file"]

BLANK = " \t\n\r"
NEWLINE = "\n\r"
KEPT_AFTER_BACKSLASH_IN_DOUBLE_QUOTES = '"\\`$'
VALID_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def parse_environment_file(text: str) -> dict[str, str]:
    """The variables a unit with ``EnvironmentFile=`` pointing at a file holding ``text`` gets."""
    found: dict[str, str] = {}
    state = "line"
    key: list[str] = []
    value: list[str] = []
    trailing_blanks = 0  # blanks at the end of a bare value so far (dropped if the line ends)

    def assign(strip: bool) -> None:
        name = "".join(key).rstrip(BLANK)
        text = "".join(value[: len(value) - trailing_blanks] if strip else value)
        if VALID_NAME.fullmatch(name):
            found[name] = text

    for c in text:
        if state == "line":
            if c in "#;":
                state = "comment"
            elif c not in BLANK:
                state, key, value = "key", [c], []
        elif state == "key":
            if c in NEWLINE:
                state = "line"  # no "=": not an assignment
            elif c == "=":
                state, trailing_blanks = "before value", 0
            else:
                key.append(c)
        elif state == "before value":
            if c in NEWLINE:
                assign(strip=False)
                state = "line"
            elif c == "'":
                state = "single"
            elif c == '"':
                state = "double"
            elif c == "\\":
                state = "bare escape"
            elif c not in BLANK:
                state, trailing_blanks = "bare", 0
                value.append(c)
        elif state == "bare":
            if c in NEWLINE:
                assign(strip=True)
                state = "line"
            elif c == "\\":
                state, trailing_blanks = "bare escape", 0
            else:
                trailing_blanks = trailing_blanks + 1 if c in BLANK else 0
                value.append(c)
        elif state == "bare escape":
            state = "bare"
            if c not in NEWLINE:
                value.append(c)
        elif state == "single":
            if c == "'":
                state = "before value"
            else:
                value.append(c)
        elif state == "double":
            if c == '"':
                state = "before value"
            elif c == "\\":
                state = "double escape"
            else:
                value.append(c)
        elif state == "double escape":
            state = "double"
            if c in KEPT_AFTER_BACKSLASH_IN_DOUBLE_QUOTES:
                value.append(c)
            elif c not in NEWLINE:
                value.extend(("\\", c))
        elif state == "comment":
            if c == "\\":
                state = "comment escape"
            elif c in NEWLINE:
                state = "line"
        elif state == "comment escape":
            state = "comment"
    if state not in ("line", "key", "comment", "comment escape"):
        assign(strip=state == "bare")
    return found


def read_environment_file(path: Path) -> dict[str, str]:
    """``parse_environment_file`` of a file (UTF-8, as systemd requires)."""
    return parse_environment_file(path.read_text(encoding="utf-8"))
