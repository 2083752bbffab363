"""``docs/reference/participant-api.md``: the participant JSON API, rendered from the OpenAPI schema
FastAPI makes of ``app.participant.api``'s routes and pydantic schemas.

The schema is built from the router alone (no database, no study), so the page is the same on
every machine; development mode serves the same schema at ``/openapi.json``.
"""

from __future__ import annotations

import json
from typing import Any

from app.docs_reference.markdown import GENERATED, cell, code, table

__all__ = ["render", "schema"]


def schema() -> dict[str, Any]:
    from fastapi import FastAPI
    from fastapi.openapi.utils import get_openapi

    from app.participant import api

    app = FastAPI()
    app.include_router(api.router)
    return get_openapi(title="leaderid participant API", version="1", routes=app.routes)


def _type(prop: dict[str, Any]) -> str:
    if "$ref" in prop:
        name = prop["$ref"].rsplit("/", 1)[-1]
        return f"[{name}](#{name.lower()})"
    if "anyOf" in prop:
        return " or ".join(_type(p) for p in prop["anyOf"])
    if prop.get("type") == "array":
        return "array of " + _type(prop.get("items", {}))
    if "enum" in prop:
        return " \\| ".join(code(json.dumps(v)) for v in prop["enum"])
    if "const" in prop:
        return code(json.dumps(prop["const"]))
    return prop.get("type", "any")


def _bounds(prop: dict[str, Any]) -> str:
    words = {"minimum": "≥ {}", "maximum": "≤ {}", "exclusiveMinimum": "> {}",
             "exclusiveMaximum": "< {}", "minLength": "at least {} characters",
             "maxLength": "at most {} characters", "pattern": "matches `{}`",
             "minItems": "at least {} items", "maxItems": "at most {} items"}
    found = [words[k].format(prop[k]) for k in words if k in prop]
    for sub in prop.get("anyOf", []):
        found += [words[k].format(sub[k]) for k in words if k in sub]
    return ", ".join(found)


def _body(content: dict[str, Any]) -> str:
    json_body = content.get("application/json", {}).get("schema", {})
    return _type(json_body) if json_body else ", ".join(code(k) for k in content)


def _operation(path: str, method: str, op: dict[str, Any]) -> str:
    out = [f"### `{method.upper()} {path}`\n", cell(op.get("description") or op.get("summary", "")) + "\n"]
    params = [[code(p["name"]), cell(p["in"]), "yes" if p.get("required") else "no",
               _type(p.get("schema", {})), cell(_bounds(p.get("schema", {}))),
               cell(p.get("description", ""))] for p in op.get("parameters", [])]
    if params:
        out.append(table(["Parameter", "In", "Required", "Type", "Bounds", "Meaning"], params))
    if "requestBody" in op:
        out.append(f"Request body: {_body(op['requestBody'].get('content', {}))}\n")
    rows = [[code(status), cell(r.get("description", "")), _body(r.get("content", {}))]
            for status, r in sorted(op.get("responses", {}).items())]
    out.append(table(["Status", "Meaning", "Body"], rows))
    return "\n".join(out)


def _component(name: str, spec: dict[str, Any]) -> str:
    required = set(spec.get("required", []))
    rows = [[code(prop), _type(p), "yes" if prop in required else "no", cell(_bounds(p)),
             cell(p.get("description", ""))] for prop, p in spec.get("properties", {}).items()]
    text = f"### {name}\n\n" + (cell(spec.get("description", "")) + "\n\n" if spec.get("description") else "")
    return text + (table(["Field", "Type", "Required", "Bounds", "Meaning"], rows) if rows else "")


def render() -> str:
    from app.participant import api

    spec = schema()
    out = [GENERATED, "# Participant JSON API\n",
           cell((api.__doc__ or "").strip()) + "\n",
           "Every route answers only the participant's own session (its cookie is set when they "
           "enter the study).\n", "## Routes\n"]
    for path, methods in spec["paths"].items():
        for method, op in methods.items():
            out.append(_operation(path, method, op))
    out.append("## Schemas\n")
    for name, component in sorted(spec.get("components", {}).get("schemas", {}).items()):
        out.append(_component(name, component))
    return "\n".join(out)
