"""Reading a pydantic model's fields for the reference: a key's type, default, bounds and allowed
values in words, and values that break each bound (to show the error a bad value gets).

Everything here comes from the ``FieldInfo`` that pydantic validates with, so the words cannot
promise a bound the check does not make.
"""

from __future__ import annotations

import json
import types
import typing
from pathlib import Path
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

__all__ = ["allowed", "bad_values", "bounds", "default_of", "is_model", "list_item", "literal_values",
           "toml", "type_words", "unwrap"]

_NAMES = {int: "integer", float: "float", str: "string", bool: "boolean", Path: "path"}


def unwrap(annotation: Any) -> tuple[Any, bool, list[Any]]:
    """(the type without ``None``/``Annotated``, whether None is allowed, metadata of Annotated)."""
    optional, meta = False, []
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            annotation, *extra = typing.get_args(annotation)
            meta += extra
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(annotation) if a is not type(None)]
            optional = optional or len(args) < len(typing.get_args(annotation))
            if len(args) != 1:
                return annotation, optional, meta
            annotation = args[0]
        else:
            return annotation, optional, meta


def is_model(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def list_item(annotation: Any) -> Any | None:
    """The item type of ``tuple[X, ...]`` / ``list[X]``, else None."""
    if typing.get_origin(annotation) in (tuple, list):
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        return args[0] if args else Any
    return None


def literal_values(annotation: Any) -> tuple[Any, ...]:
    return typing.get_args(annotation) if typing.get_origin(annotation) is typing.Literal else ()


def type_words(annotation: Any) -> str:
    base, optional, _ = unwrap(annotation)
    origin = typing.get_origin(base)
    if origin in (typing.Union, types.UnionType):
        words = " or ".join(type_words(a) for a in typing.get_args(base))
    elif literal_values(base):
        kinds = {_NAMES.get(type(v), type(v).__name__) for v in literal_values(base)}
        words = " or ".join(sorted(kinds))
    elif typing.get_origin(base) is dict or base is dict:
        words = "table (name = value)"
    elif (item := list_item(base)) is not None:
        words = ("list of " + ("tables" if is_model(unwrap(item)[0]) else type_words(item)))
    else:
        words = _NAMES.get(base, getattr(base, "__name__", str(base)))
    return words + (" (optional)" if optional else "")


def allowed(annotation: Any) -> tuple[Any, ...]:
    """The values a Literal (or a list of Literal items) allows, else ()."""
    base, _, _ = unwrap(annotation)
    if typing.get_origin(base) in (typing.Union, types.UnionType):
        return tuple(v for a in typing.get_args(base) for v in allowed(a))
    item = list_item(base)
    return literal_values(unwrap(item)[0] if item is not None else base)


def _limits(meta: list[Any]) -> dict[str, Any]:
    found: dict[str, Any] = {}
    for m in meta:
        if isinstance(m, FieldInfo):  # Annotated[int, Field(ge=2)]: the bounds are in its metadata
            found.update(_limits(m.metadata))
            continue
        for name in ("gt", "ge", "lt", "le", "min_length", "max_length", "pattern"):
            value = getattr(m, name, None)
            if value is not None:
                found[name] = value
    return found


def field_limits(field: FieldInfo) -> dict[str, Any]:
    """Bounds of the field itself and of a list's items (``item_`` before the name)."""
    limits = _limits(field.metadata)
    item = list_item(unwrap(field.annotation)[0])
    if item is not None:
        limits.update({f"item_{k}": v for k, v in _limits(unwrap(item)[2]).items()})
    return limits


_WORDS = {"gt": "> {}", "ge": "≥ {}", "lt": "< {}", "le": "≤ {}", "min_length": "at least {} characters",
          "max_length": "at most {} characters", "pattern": "matches `{}`"}


def bounds(field: FieldInfo) -> str:
    words = []
    for name, value in field_limits(field).items():
        item = name.startswith("item_")
        text = _WORDS[name.removeprefix("item_")].format(value)
        if name in ("min_length", "max_length") and list_item(unwrap(field.annotation)[0]) is not None:
            text = text.replace(" characters", " items")
        words.append(("each " if item else "") + text)
    return ", ".join(words)


def default_of(field: FieldInfo) -> Any:
    """The default, or PydanticUndefined for a required key."""
    if field.default_factory is not None:
        return field.default_factory()
    return field.default


def toml(value: Any) -> str:
    """``value`` written as TOML writes it (strings JSON-quoted, which TOML reads the same)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml(v) for v in value) + "]"
    if isinstance(value, (str, Path)):
        return json.dumps(str(value), ensure_ascii=False)
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _bad_scalar(base: Any, limits: dict[str, Any], prefix: str = "") -> list[Any]:
    get = lambda name: limits.get(prefix + name)  # noqa: E731
    out: list[Any] = []
    if literal_values(base):
        out.append("bogus")
    if base in (int, float):
        if get("ge") is not None:
            out.append(get("ge") - 1)
        if get("gt") is not None:
            out.append(get("gt"))
        if get("le") is not None:
            out.append(get("le") + 1)
        out.append("many")
    if base is bool:
        out.append("maybe")
    if base in (str, Path):
        if get("pattern") is not None:
            out.append("Not Allowed!")
        if get("min_length"):
            out.append("")
        if get("max_length") is not None:
            out.append("x" * (get("max_length") + 1))
        out.append(5)
    return out


def bad_values(field: FieldInfo) -> list[Any]:
    """Values of the key that the check refuses, the most telling first (the first that is
    refused is shown on the page)."""
    base, _, _ = unwrap(field.annotation)
    limits = field_limits(field)
    if typing.get_origin(base) in (typing.Union, types.UnionType):
        out = ["bogus"] if allowed(base) else []
        for arg in typing.get_args(base):
            if list_item(arg) is not None:
                out.append([])
        return out + [5]
    item = list_item(base)
    if item is not None:
        inner = unwrap(item)[0]
        out = [[v] for v in _bad_scalar(inner, limits, "item_")]
        if limits.get("min_length"):
            out.insert(0, [])
        return out + ["not a list"]
    return _bad_scalar(base, limits)


def required(field: FieldInfo) -> bool:
    return default_of(field) is PydanticUndefined
