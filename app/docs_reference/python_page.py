"""``docs/reference/python-sim.md``: the Python API of ``sim``, one mkdocstrings block per module.

The modules are found by walking the package, so a new module of ``sim`` appears on the page (and a
stale page fails ``--check``); mkdocstrings renders each from its docstrings at build time.
"""

from __future__ import annotations

import pkgutil

from app.docs_reference.markdown import GENERATED

__all__ = ["modules", "render"]

# The command-line glue is documented on the CLI page; its functions are argparse handlers.
SKIP = {"sim.commands"}


def modules() -> list[str]:
    import sim

    return [f"sim.{info.name}" for info in sorted(pkgutil.iter_modules(sim.__path__), key=lambda i: i.name)
            if not info.name.startswith("_") and f"sim.{info.name}" not in SKIP]


def render() -> str:
    import sim

    first = (sim.__doc__ or "").strip().split("\n\n")
    out = [GENERATED, "# Python API: `sim`\n",
           "The simulator imports nothing else of leaderid, so it can be used on its own "
           "(`from sim import LeaderFollowerEnv`). " + " ".join(" ".join(p.split()) for p in first) + "\n"]
    for name in modules():
        out.append(f"## `{name}`\n\n::: {name}\n    options:\n      show_root_heading: false\n"
                   f"      heading_level: 3\n")
    return "\n".join(out)
