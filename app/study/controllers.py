"""A study's own controllers: conditions that name a controller from outside leaderid.

A study file can list, among its ``conditions``, besides bundled names:

- a reference as it is: ``"my_team.policy:controller"``, the name of a ``leaderid.controllers``
  entry point, or the path of a checkpoint; its condition gets a short stored name derived from
  it (``training.controller_refs.stored_name``, e.g. ``controller-1f2e3d4c``);
- a table that names it: ``{ name = "my-team", controller = "my_team.policy:controller" }``;
- a name that a ``[controllers]`` table maps to a reference (``my-team = "my_team.policy:controller"``).

Every form ends up as the same thing: ``conditions`` holds the short names (what the database,
the monitor, the stimulus set and the exports call the conditions), and ``controllers`` maps each
name to its full reference, kept in the study's record (the snapshot in the database). Each name
is registered as an alias so that loading the condition's "algorithm" by name loads the
reference, in this process and the processes it starts. This module imports no torch; the
controllers themselves are loaded and checked when the site starts (``app.server.prepare``).
"""

from __future__ import annotations

from typing import Any

from training import controller_refs as refs

__all__ = ["check_references", "normalise_conditions", "register_controllers"]


def _needs_a_name(entry: str) -> bool:
    """Whether a condition string is a reference rather than a name."""
    if refs.is_module_reference(entry) or ":" in entry:
        return True
    if "/" in entry or "\\" in entry or entry.endswith((".pt", ".json")):
        return True
    return refs.stored_name(entry) != entry  # e.g. an entry point whose name is too long


def normalise_conditions(data: Any) -> Any:
    """The raw study table with every condition a name and ``controllers`` filled in."""
    if not isinstance(data, dict) or not isinstance(data.get("conditions"), list | tuple):
        return data
    given = data.get("controllers", {})
    if not isinstance(given, dict):
        raise ValueError("controllers: a table of condition name = \"controller reference\"")
    controllers = {str(k): v for k, v in given.items()}
    names = []
    for position, entry in enumerate(data["conditions"]):
        where = f"conditions[{position}]"
        if isinstance(entry, dict):
            unknown = sorted(set(entry) - {"name", "controller"})
            if unknown or not isinstance(entry.get("controller"), str):
                raise ValueError(f"{where}: a condition given as a table has controller = "
                                 f"\"module:attribute\" (or an entry point or checkpoint) and "
                                 f"optionally name = \"short-name\""
                                 + (f"; unknown key {', '.join(unknown)}" if unknown else ""))
            reference = entry["controller"]
            name = entry.get("name", refs.stored_name(reference))
            refs.check_name(name, f"{where}: name")
        elif isinstance(entry, str) and entry not in controllers and _needs_a_name(entry):
            reference, name = entry, refs.stored_name(entry)
        else:
            names.append(entry)
            continue
        if controllers.get(name, reference) != reference:
            raise ValueError(f"{where}: the name {name!r} is given to two controllers "
                             f"({controllers[name]!r} and {reference!r})")
        controllers[name] = reference
        names.append(name)
    return {**data, "conditions": names, "controllers": controllers}


def register_controllers(conditions: Any, controllers: dict[str, str]) -> None:
    """Check the names against the conditions and make each one load its reference."""
    if controllers and not isinstance(conditions, tuple):
        raise ValueError("controllers: a study with conditions = \"auto\" runs the bundled "
                         "controllers only; list the conditions to add your own")
    for name, reference in controllers.items():
        refs.check_name(name, "controllers: name")
        if name not in conditions:
            raise ValueError(f"controllers: {name!r} is not one of the conditions "
                             f"({', '.join(conditions)}); list it in conditions or remove it")
        if not isinstance(reference, str) or not reference:
            raise ValueError(f"controllers: {name} must be a controller reference (\"module:attribute\", "
                             f"an entry point name or a checkpoint path)")
        refs.register_alias(name, reference)


def check_references(controllers: dict[str, str]) -> None:
    """What can be known before loading: each module importable, entry point installed, file there."""
    for name, reference in controllers.items():
        try:
            refs.check_reference(reference)
        except ValueError as exc:
            raise ValueError(f"conditions: {name}: {exc}") from None
