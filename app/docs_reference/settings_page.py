"""``docs/reference/settings.md``: every setting of the site and the environment variable(s) that
set it, from ``app.settings.Settings``.

A setting's meaning is its ``Field(description=...)``, or else the comment written above it in
``app/settings.py``, so the page says what the source says and nothing else.
"""

from __future__ import annotations

import inspect
import io
import re
import tokenize
from pathlib import Path
from typing import Any

from pydantic import AliasChoices
from pydantic_core import PydanticUndefined

from app.docs_reference import models as m
from app.docs_reference.markdown import GENERATED, cell, code, table

__all__ = ["comments_above", "env_names", "render", "setting_env_names"]

_FIELD = re.compile(r"^    ([a-z_][a-z0-9_]*)\s*:")


def comments_above(source: str) -> dict[str, str]:
    """Field name to the comment block right above it; a later field of the same run (no blank
    line between) gets the block too when the block names it."""
    lines = source.splitlines()
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT and tok.line.strip().startswith("#"):
            comments[tok.start[0] - 1] = tok.string.lstrip("#").strip()
    out: dict[str, str] = {}
    current: list[str] = []
    fresh = False  # the comment block ends right above this line
    for i, line in enumerate(lines):
        if i in comments:
            if i == 0 or (i - 1) not in comments:
                current = []
            current.append(comments[i])
            fresh = True
        elif not line.strip():
            current, fresh = [], False
        elif match := _FIELD.match(line):
            name, text = match.group(1), " ".join(current)
            if fresh and current:
                out.setdefault(name, text)
            elif current and name.lower() in text.lower():
                # A comment above a run of settings speaks for the later ones it names.
                out.setdefault(name, text)
            fresh = False
        elif line.startswith("    @") or line.startswith("    def "):
            current, fresh = [], False
    return out


def env_names(name: str, field: Any, prefix: str) -> list[str]:
    alias = field.validation_alias
    if isinstance(alias, AliasChoices):
        return [str(c) for c in alias.choices]
    if isinstance(alias, str):
        return [alias]
    return [(prefix + name).upper()]


def setting_env_names() -> set[str]:
    """Every environment variable a setting is read from."""
    from app.settings import Settings

    prefix = Settings.model_config.get("env_prefix", "")
    return {n for name, field in Settings.model_fields.items() for n in env_names(name, field, prefix)}


def _default(value: Any) -> str:
    if value is PydanticUndefined:
        return "required"
    if value is None:
        return "unset"
    if isinstance(value, list):
        return code(", ".join(_path(v) for v in value))
    return code(_path(value))


def _path(value: Any) -> str:
    """A default path inside the installed package is shown as the repository path it comes from."""
    if isinstance(value, Path) and value.is_absolute():
        import app

        root = Path(app.__file__).resolve().parent.parent
        try:
            return str(value.resolve().relative_to(root))
        except ValueError:
            return str(value)
    return str(value)


def render() -> str:
    from app import settings as module
    from app.settings import Settings

    notes = comments_above(inspect.getsource(Settings))
    prefix = Settings.model_config.get("env_prefix", "")
    rows = []
    for name, field in Settings.model_fields.items():
        kind = m.type_words(field.annotation).replace("SecretStr", "secret string")
        values = " \\| ".join(code(v) for v in m.allowed(field.annotation))
        rows.append([" ".join(code(n) for n in env_names(name, field, prefix)), cell(kind),
                     _default(m.default_of(field)), values, cell(m.bounds(field)),
                     cell(field.description or notes.get(name, ""))])
    intro = (module.__doc__ or "").strip()
    env_file = Settings.model_config.get("env_file")
    return "\n".join([
        GENERATED, "# Settings and environment variables\n",
        cell(intro) + "\n",
        f"Each setting is read once, when the site starts, from its environment variable or from a "
        f"`{env_file}` file in the working directory (the environment wins). Names are not case "
        f"sensitive. A list is a JSON list or, where the meaning says so, a comma-separated list.\n",
        table(["Variable", "Type", "Default", "Allowed values", "Bounds", "Meaning"], rows)])
