"""``docs/reference/study-file.md``: every key of a study file, from ``StudyDefinition`` itself.

Type, default, bounds and allowed values are read from the pydantic fields that check a file; the
error each bad value gets is the one ``load_study_definition`` raises for it, found by loading the
bundled default study with that one value changed. ``study_keys`` is the set of dotted keys the
docs tests check TOML snippets against.
"""

from __future__ import annotations

import copy
import tempfile
import tomllib
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from app.docs_reference import models as m
from app.docs_reference.markdown import GENERATED, cell, code, table

__all__ = ["RULES", "free_tables", "load_error", "render", "sections", "study_keys"]

# Combinations of keys that break a rule between keys (the model's validators); the page shows
# what each gets. A rule that stops refusing its case fails the generation, so the list is kept true.
RULES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("design = \"within\" without trials_per_block", {"design": "within", "-trials": None}),
    ("trials_per_block in a between-subjects study", {"trials_per_block": 10}),
    ("design = \"within\" with trials", {"design": "within", "trials_per_block": 10}),
    ("a pool smaller than trials", {"pool": 20}),
    ("exclude_if_catch_failed without catch trials", {"exclude_if_catch_failed": 1}),
    ("exclude_if_catch_failed above catch_trials", {"catch_trials": 2, "exclude_if_catch_failed": 3}),
    ("a factor also set study-wide", {"factors": {"n_agents": [6, 12]}}),
    ("a factor with one level", {"-n_agents": None, "factors": {"n_agents": [6]}}),
    ("an unknown factor", {"factors": {"speed": [1, 2]}}),
    ("a slider start outside min..max", {"confidence": {"start": 150}}),
    ("a comprehension answer that is not an option", {"comprehension.0.answer": 7}),
    ("an unknown key", {"colour": "red"}),
)


def base_study() -> dict[str, Any]:
    from app.paths import DEFAULT_STUDY_FILE

    return tomllib.loads(Path(DEFAULT_STUDY_FILE).read_text(encoding="utf-8"))


def load_error(data: dict[str, Any]) -> str | None:
    """What ``load_study_definition`` says about ``data`` (None: it loads), without the path."""
    from app.study.definition import load_study_definition

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "study.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")
        try:
            load_study_definition(path)
        except ValueError as exc:
            return str(exc).removeprefix(f"{path}: ")
    return None


def sections() -> list[tuple[str, str, type[BaseModel]]]:
    """(heading, dotted prefix, model) of the top level and of every table, in file order."""
    from app.study.definition import StudyDefinition

    out: list[tuple[str, str, type[BaseModel]]] = [("Top-level keys", "", StudyDefinition)]
    for name, field in StudyDefinition.model_fields.items():
        base = m.unwrap(field.annotation)[0]
        item = m.list_item(base)
        if m.is_model(base):
            out.append((f"[{name}]", f"{name}.", base))
        elif item is not None and m.is_model(m.unwrap(item)[0]):
            out.append((f"[[{name}]]", f"{name}.", m.unwrap(item)[0]))
    return out


def study_keys() -> set[str]:
    """Every dotted key a study file may hold (``video.fps``, ``comprehension.answer``) and the
    table names themselves."""
    keys = set()
    for _, prefix, model in sections():
        if prefix:
            keys.add(prefix[:-1])
        keys.update(prefix + name for name in model.model_fields
                    if not (not prefix and m.is_model(m.unwrap(model.model_fields[name].annotation)[0])))
    return keys


def free_tables() -> set[str]:
    """Top-level keys that are tables of the file's own names (``[controllers]``): their keys are
    the study's, not the definition's."""
    from app.study.definition import StudyDefinition

    return {name for name, field in StudyDefinition.model_fields.items()
            if typing.get_origin(m.unwrap(field.annotation)[0]) is dict}


def _set(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set (or with a leading ``-`` remove) a dotted key; a number indexes a list of tables."""
    remove = dotted.startswith("-")
    *parents, last = dotted.lstrip("-").split(".")
    node: Any = data
    for part in parents:
        node = node[int(part)] if part.isdigit() else node.setdefault(part, {})
    if remove:
        node.pop(last, None)
    elif isinstance(value, dict) and isinstance(node.get(last), dict):
        node[last].update(value)
    else:
        node[last] = value


def _with(changes: dict[str, Any]) -> dict[str, Any]:
    data = copy.deepcopy(base_study())
    for key, value in changes.items():
        _set(data, key, value)
    return data


def _factor_home(name: str) -> str:
    """Where a factor is set study-wide: at the top (n_agents) or in [video] (clutter, seconds)."""
    from app.study.definition import StudyDefinition

    return name if name in StudyDefinition.model_fields else f"video.{name}"


def _first_error(prefix: str, name: str, field: Any) -> tuple[Any, str] | None:
    where = prefix.rstrip(".")
    for bad in m.bad_values(field):
        if where == "factors":
            changes = {f"-{_factor_home(name)}": None, "factors": {name: bad}}
        elif where in ("comprehension", "questionnaire"):
            changes = {f"{where}.0.{name}": bad}
        else:
            changes = {prefix + name: bad}
        error = load_error(_with(changes))
        if error is not None:
            return bad, error
    return None


def _describe(prefix: str, name: str, field: Any) -> str:
    if field.description:
        return field.description
    if prefix == "factors.":  # a factor's levels: the study-wide key it varies says what it is
        return f"Two or more levels of {_factor_home(name)}, crossed with the algorithms."
    return ""


def _section(heading: str, prefix: str, model: type[BaseModel]) -> tuple[str, list[list[str]]]:
    rows, errors = [], []
    for name, field in model.model_fields.items():
        base = m.unwrap(field.annotation)[0]
        if not prefix and m.is_model(base):
            continue  # a table: its own section below
        if not prefix and (item := m.list_item(base)) is not None and m.is_model(m.unwrap(item)[0]):
            continue
        default = m.default_of(field)
        shown = "required" if default is PydanticUndefined else (
            "unset" if default is None else code(m.toml(list(default) if isinstance(default, tuple)
                                                      else default)))
        values = " \\| ".join(code(m.toml(v)) for v in m.allowed(field.annotation))
        rows.append([code(prefix + name), cell(m.type_words(field.annotation)), shown, values,
                     cell(m.bounds(field)), cell(_describe(prefix, name, field))])
        found = _first_error(prefix, name, field)
        if found is not None:
            errors.append([code(prefix + name), code(f"{name} = {m.toml(found[0])}"), cell(found[1])])
    doc = (model.__doc__ or "").strip().split("\n\n")[0] if prefix else ""
    text = f"## `{heading}`\n\n" if prefix else f"## {heading}\n\n"
    if doc and not doc.startswith(("A part of", "Create a new model")):
        text += cell(doc) + "\n\n"
    text += table(["Key", "Type", "Default", "Allowed values", "Bounds", "Meaning"], rows)
    return text, errors


def render() -> str:
    out = [GENERATED, "# Study file\n",
           "A study is one TOML (or YAML) file: `leaderid serve --study FILE`, or several in "
           "`LEADERID_STUDY_FILES`. The bundled default study, `app/studies/default.toml`, is a "
           "commented example of every key. Keys are written as in the file: `video.fps` is `fps` "
           "in the `[video]` table, `comprehension.answer` is `answer` in each `[[comprehension]]` "
           "table. A key that is not listed here is an error, and so is a value outside its "
           "bounds: the site refuses to start and says which key is wrong (the errors below are "
           "the messages it prints, before the file's path).\n"]
    all_errors: list[list[str]] = []
    for heading, prefix, model in sections():
        text, errors = _section(heading, prefix, model)
        out.append(text)
        all_errors += errors
    out.append("## The error a bad value gets\n\nEach row loads the default study with one key "
               "changed to a value outside what the key allows.\n")
    out.append(table(["Key", "Bad value", "Error"], all_errors))
    rule_rows = []
    for what, changes in RULES:
        error = load_error(_with(changes))
        if error is None:
            raise AssertionError(f"the study-file rule case {what!r} now loads without an error: "
                                 f"update RULES in {__name__}")
        shown = "; ".join(f"no {k[1:]}" if k.startswith("-") else f"{k} = {m.toml(v)}"
                          for k, v in changes.items())
        rule_rows.append([cell(what), code(shown), cell(error)])
    out.append("## Rules between keys\n\nEach row loads the default study with the changes shown.\n")
    out.append(table(["Case", "Changes to the default study", "Error"], rule_rows))
    return "\n".join(out)
