"""``docs/reference/exports.md``: every file ``leaderid export`` (and the researcher pages) write,
and every column of each, from the column lists the export itself writes
(``app.researcher.columns``, ``app.researcher.tables``, ``app.researcher.human_vs_ai``).

What each file is comes from the bullet list of ``app.researcher.exports``' docstring. The tests
compare ``FILES`` with the headers of a real export, so a renamed or added column cannot pass by.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from app.docs_reference.markdown import GENERATED, cell, code, table

__all__ = ["FILES", "columns_of", "render"]


def _trials() -> list:
    from app.researcher.columns import TRIAL_COLUMNS

    return list(TRIAL_COLUMNS)


def _participants() -> list:
    from app.researcher.columns import PARTICIPANT_COLUMNS
    from app.researcher.tables import Column

    # questionnaire_columns(study) adds one per question; shown with the key as a placeholder.
    return [*PARTICIPANT_COLUMNS, Column("q_KEY", "string", "free text",
                                         "Answer to the end questionnaire's question KEY (one "
                                         "column per [[questionnaire]] entry).")]


def _const(name: str) -> Callable[[], list]:
    def get() -> list:
        from app.researcher import columns

        return list(getattr(columns, name))
    return get


def _dictionary() -> list:
    from app.researcher.tables import DICTIONARY_COLUMNS

    return list(DICTIONARY_COLUMNS)


def _human_vs_ai() -> list:
    from app.researcher.human_vs_ai import COLUMNS

    return list(COLUMNS)


def _ai_seeds() -> list:
    from app.researcher.columns import AI_SEED_COLUMNS

    return list(AI_SEED_COLUMNS)


# (file, its columns, when it is written): in the order the export writes them.
FILES: tuple[tuple[str, Callable[[], list], str], ...] = (
    ("trials.csv", _trials, "always"),
    ("participants.csv", _participants, "always"),
    ("summary.csv", _const("SUMMARY_COLUMNS"), "always"),
    ("condition-tests.csv", _const("TEST_COLUMNS"), "always"),
    ("repeated-measures.csv", _const("GEE_COLUMNS"), "within-subjects studies (design = \"within\")"),
    ("catch.csv", _const("CATCH_COLUMNS"), "studies with catch_trials"),
    ("human-vs-ai.csv", _human_vs_ai, "unless `leaderid export --no-ai`"),
    ("human-vs-ai-seeds.csv", _ai_seeds, "with human-vs-ai.csv"),
    ("data-dictionary.csv", _dictionary, "always: a row for every column of every file written"),
)


def columns_of(name: str) -> list[str]:
    """The header of the export file ``name`` as the reference lists it."""
    for file, columns, _ in FILES:
        if file == name:
            return [c.name for c in columns()]
    raise KeyError(name)


def _what(doc: str) -> dict[str, str]:
    """``- ``name``: text`` bullets of a docstring, file name to text."""
    found = {}
    for match in re.finditer(r"^- ``([\w.-]+)``(?: \(([^)]*)\))?: (.*?)(?=^- |^\s*$)", doc, re.M | re.S):
        text = " ".join(match.group(3).split()).rstrip(";.")
        found[match.group(1)] = text[:1].upper() + text[1:] + "."
    return found


def render() -> str:
    from app.researcher import ai_seeds, exports, human_vs_ai

    what = _what(exports.__doc__ or "")
    what.setdefault("human-vs-ai.csv", (human_vs_ai.__doc__ or "").strip().splitlines()[0])
    what.setdefault("human-vs-ai-seeds.csv", " ".join((ai_seeds.__doc__ or "").split("\n\n")[1].split()))
    intro = (exports.__doc__ or "").split("\n\n")
    closing = " ".join(p for p in intro if not p.lstrip().startswith(("-", "``collect", "``write")))
    out = [GENERATED, "# Export files and columns (data dictionary)\n",
           "`leaderid export --study NAME --out DIR` writes these files; the researcher pages serve "
           "the same bytes, and `data-dictionary.csv` in every export holds the rows of the tables "
           "below for the files it came with. `human-study.png` is the figure of summary.csv.\n",
           cell(closing) + "\n"]
    for name, columns, when in FILES:
        out.append(f"## `{name}`\n")
        out.append(cell(what.get(name, "")) + f" Written: {when}.\n")
        out.append(table(["Column", "Type", "Unit", "Meaning"],
                         [[code(c.name), cell(c.type), cell(c.unit), cell(c.description)]
                          for c in columns()]))
    return "\n".join(out)
