"""References to controllers that live outside this package, and the short names they go by.

A researcher's own team plugs in without editing leaderid, in one of three ways:

- ``module:attribute`` (``my_team.policy:controller``): the attribute is a controller (it has
  ``act``), or a class or function that makes one when called with no arguments;
- an entry point of the group ``leaderid.controllers`` in an installed package's metadata
  (``[project.entry-points."leaderid.controllers"] my-team = "my_team.policy:controller"``): its
  name works like a bundled name;
- the path of a checkpoint (``.pt``) or genome (``.json``), as before.

Such a reference is often no good as the name stored for a condition: the database keeps
condition names in 64 characters, and ``/`` separates a condition's factor levels
(``ours/high-clutter``). So a condition names its controller with a short, safe name: the one a
study file gives (``{ name = "my-team", controller = "my_team.policy:controller" }``), or one
derived from the reference (a slug of its last part and 8 hex digits of its SHA-256, e.g.
``controller-1f2e3d4c``). ``register_alias`` makes that name load the reference, in this process
and in every process it starts (the table travels in the environment variable
``LEADERID_CONTROLLER_ALIASES``, because the stimulus builder's workers are spawned fresh and
uvicorn's workers start from the environment). This module imports no torch: the study site
checks study files with it before any controller is loaded.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
from importlib import metadata
from pathlib import Path

__all__ = ["ALIASES_ENV", "ENTRY_POINT_GROUP", "MAX_NAME", "aliases", "check_name",
           "check_reference", "entry_point", "entry_point_names", "is_module_reference",
           "register_alias", "resolve_alias", "stored_name"]

ENTRY_POINT_GROUP = "leaderid.controllers"
ALIASES_ENV = "LEADERID_CONTROLLER_ALIASES"
# Condition names are stored in 64 characters, and with [factors] a name gets up to 38 more
# ("/20-agents/medium-clutter/0.25s/probe"); 24 leaves room for all of them.
MAX_NAME = 24
_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_MODULE_REFERENCE = re.compile(rf"^{_IDENT}(\.{_IDENT})*:{_IDENT}(\.{_IDENT})*$")
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


def is_module_reference(text: str) -> bool:
    return bool(_MODULE_REFERENCE.match(text))


def entry_point_names() -> list[str]:
    return sorted({ep.name for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)})


def entry_point(name: str) -> metadata.EntryPoint | None:
    found = [ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    return found[0] if found else None


def check_name(name: str, what: str = "name") -> str:
    """A condition's stored name: letters, digits, ``-`` and ``_``, at most MAX_NAME characters."""
    if not isinstance(name, str) or not _SAFE_NAME.match(name) or len(name) > MAX_NAME:
        raise ValueError(
            f"{what} {name!r} cannot name a condition: use 1 to {MAX_NAME} letters, digits, '-' "
            f"or '_', starting with a letter or digit (no '/', which separates factor levels, "
            f"and no ':' or '.')")
    return name


def stored_name(reference: str) -> str:
    """The reference itself when it is a safe short name, else a slug and a short hash of it."""
    if _SAFE_NAME.match(reference) and len(reference) <= MAX_NAME:
        return reference
    if is_module_reference(reference):
        tail = reference.rsplit(":", 1)[1].rsplit(".", 1)[-1]
    else:
        path = Path(reference)
        generic = path.stem in ("checkpoint", "genome", "policy", "model")
        tail = path.parent.name if generic and path.parent.name else path.stem
    slug = re.sub(r"[^a-z0-9]+", "-", tail.lower()).strip("-")[:15].strip("-") or "controller"
    return f"{slug}-{hashlib.sha256(reference.encode()).hexdigest()[:8]}"


def check_reference(reference: str) -> None:
    """What can be checked without importing the controller (and torch): the module can be found,
    the entry point is installed, the file exists. Raises ValueError saying which is wrong."""
    if is_module_reference(reference):
        module = reference.split(":", 1)[0]
        try:
            found = importlib.util.find_spec(module)
        except (ImportError, ValueError) as exc:
            found, why = None, f" ({exc})"
        else:
            why = ""
        if found is None:
            raise ValueError(f"controller {reference!r}: no module named {module!r} can be "
                             f"imported{why}; install the package that holds it (pip install "
                             f"-e PATH) or put its folder on PYTHONPATH")
        return
    if ":" in reference:
        raise ValueError(f"controller {reference!r} is not a module:attribute reference (both "
                         f"parts must be dotted Python names, e.g. my_team.policy:controller)")
    if entry_point(reference) is not None:
        return
    path = Path(reference)
    if path.suffix in (".pt", ".json") or "/" in reference or os.sep in reference:
        if not path.is_file():
            raise ValueError(f"controller {reference!r}: no checkpoint file at {path.resolve()}")
        return


def aliases() -> dict[str, str]:
    raw = os.environ.get(ALIASES_ENV)
    if not raw:
        return {}
    try:
        table = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{ALIASES_ENV} is not valid JSON ({exc}); unset it") from exc
    return {str(k): str(v) for k, v in table.items()} if isinstance(table, dict) else {}


def register_alias(name: str, reference: str) -> None:
    """Make the condition name ``name`` load ``reference`` here and in every child process."""
    check_name(name)
    table = aliases()
    if table.get(name, reference) != reference:
        raise ValueError(f"controller name {name!r} is already given to {table[name]!r}; give "
                         f"{reference!r} another name (name = \"...\" in the study file)")
    if name != reference:
        table[name] = reference
        os.environ[ALIASES_ENV] = json.dumps(table, sort_keys=True)


def resolve_alias(name: str) -> str | None:
    return aliases().get(name)
