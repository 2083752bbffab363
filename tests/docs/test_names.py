"""Every page (and the README) names only commands, flags and study keys that exist.

The conventions are in tests/docs/pages.py: shell blocks and inline ``leaderid ...`` code are
parsed against the argparse tree of app/cli.py; ``toml`` blocks are laid over the default study
and loaded.
"""

from __future__ import annotations

import copy
import re
import tomllib
from typing import Any

from app import cli
from app.docs_reference.cli_page import command_options, find_parser
from app.docs_reference.study_page import base_study, free_tables, load_error, study_keys
from tests.docs.pages import (
    SHELL,
    Block,
    blocks,
    doc_files,
    inline_commands,
    shell_commands,
    words_of,
)

PARSER = cli.build_parser()
FREE = free_tables()  # [controllers]: its keys are names the study file chooses
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_.:/-]*$|^<.*>$|^\.\.\.$|^…$")


def command_problem(command: str) -> str | None:
    """What is wrong with a ``leaderid ...`` command line, or None. ``a|b`` in a command's path
    (``leaderid train ours|cotrained``) stands for both, and both are checked."""
    words = words_of(command)
    for i, word in enumerate(words):
        if "|" in word and not word.startswith("-") and i <= 3:
            for choice in word.split("|"):
                problem = command_problem(" ".join([*words[:i], choice, *words[i + 1:]]))
                if problem:
                    return problem
            return None
    return _problem(words[1:])


def _problem(words: list[str]) -> str | None:
    path: list[str] = []
    parser = PARSER
    while words and not words[0].startswith("-"):
        word = words[0]
        if _PLACEHOLDER.match(word):
            return None  # `leaderid COMMAND --help`: the page speaks of any command
        child = find_parser(PARSER, (*path, word))
        if child is None:
            has_subs = any(a.__class__.__name__ == "_SubParsersAction" for a in parser._actions)
            if has_subs:
                return f"`leaderid {' '.join(path + [word])}` is not a command"
            break  # a positional argument of the command
        path.append(word)
        parser = child
        words = words[1:]
    known = command_options(parser)
    for word in words:
        if word == "--":
            break
        if not word.startswith("-") or re.match(r"^-\d", word) or word in ("-", "…", "..."):
            continue
        flag = word.split("=", 1)[0]
        if flag not in known:
            return f"`leaderid {' '.join(path)}` has no option {flag}"
    return None


def _commands() -> list[tuple[str, str]]:
    found = []
    for path in doc_files():
        for block in blocks(path):
            if block.language in SHELL:
                found += [(f"{block.page}:{block.line}", c) for c in shell_commands(block.text)]
        found += [(f"{path.name}:{n}", c) for n, c in inline_commands(path)]
    return found


def test_the_checks_see_the_pages_commands():
    commands = [c for _, c in _commands()]
    assert any(c.startswith("leaderid serve") for c in commands)
    assert any(c.startswith("leaderid export") for c in commands)


def test_the_command_check_can_fail():
    assert command_problem("leaderid serve --port 8001") is None
    assert command_problem("leaderid COMMAND --help") is None
    assert "no option --colour" in command_problem("leaderid serve --colour red")
    assert "not a command" in command_problem("leaderid mturk pay")
    assert "not a command" in command_problem("leaderid frobnicate")
    assert command_problem("leaderid stimuli check data/stimuli/who-leads") is None
    assert command_problem("leaderid mturk list|approve --study who-leads") is None
    assert "not a command" in command_problem("leaderid mturk list|pay --study who-leads")


def test_every_named_command_and_flag_exists():
    problems = [f"{where}: {problem} (in `{command}`)" for where, command in _commands()
                if (problem := command_problem(command))]
    assert problems == [], "\n".join(problems)


# TOML blocks that are other files than a study file, by their title.
NOT_STUDY = re.compile(r"^pyproject\.toml$|sweep")


def _checked_toml(block: Block) -> bool:
    if block.language != "toml":
        return False
    title = re.search(r'title="([^"]*)"', block.info)
    return title is None or not NOT_STUDY.search(title.group(1))


def _own_controllers(snippet: dict[str, Any]) -> bool:
    """Whether the snippet names controllers of the reader's own (a package they install, a
    checkpoint they train): those cannot load here, so only its keys are checked."""
    from training.controllers import available_controllers

    conditions = snippet.get("conditions", [])
    named = conditions if isinstance(conditions, list) else []
    bundled = set(available_controllers())
    return bool(snippet.get("controllers")) or any(
        not isinstance(c, str) or c not in bundled for c in named)


def _keys(data: dict[str, Any], prefix: str = "") -> set[str]:
    keys = set()
    for key, value in data.items():
        dotted = prefix + key
        keys.add(dotted)
        if isinstance(value, dict) and dotted not in FREE:
            keys |= _keys(value, dotted + ".")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                keys |= _keys(item, dotted + ".")
    return keys


def overlay(base: dict[str, Any], snippet: dict[str, Any]) -> dict[str, Any]:
    """``snippet`` laid over ``base``: tables merge, everything else (arrays of tables too) replaces."""
    out = copy.deepcopy(base)
    for key, value in snippet.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = overlay(out[key], value)
        else:
            out[key] = value
    if snippet.get("design") == "within":
        out.pop("trials", None)
    for factor in snippet.get("factors", {}) if isinstance(snippet.get("factors"), dict) else ():
        if factor not in snippet:
            out.pop(factor, None)
        if isinstance(out.get("video"), dict) and factor not in snippet.get("video", {}):
            out["video"].pop(factor, None)
    return out


def toml_problem(text: str) -> str | None:
    try:
        snippet = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        return f"not valid TOML ({exc})"
    unknown = sorted(_keys(snippet) - study_keys())
    if unknown:
        return f"not study-file keys: {', '.join(unknown)}"
    if _own_controllers(snippet):
        return None
    return load_error(overlay(base_study(), snippet))


def test_the_study_check_can_fail():
    assert toml_problem('catch_trials = 2\n[video]\nclutter = "high"') is None
    assert toml_problem('design = "within"\ntrials_per_block = 12\nconditions = ["naive", "ours"]') is None
    assert "video.colour" in toml_problem('[video]\ncolour = "red"')
    assert "n_agents" in toml_problem("n_agents = 1")
    assert toml_problem('conditions = ["scripted_pd", "my_team.policy:controller"]') is None
    assert "colour" in toml_problem('conditions = ["my_team.policy:controller"]\ncolour = 1')


def test_every_study_snippet_is_a_valid_study():
    checked, problems = 0, []
    for path in doc_files():
        for block in blocks(path):
            if _checked_toml(block):
                checked += 1
                if (problem := toml_problem(block.text)) is not None:
                    problems.append(f"{block.page}:{block.line}: {problem}")
    assert problems == [], "\n".join(problems)
    assert checked >= 1, "no study-file snippet in the docs: is the ```toml convention still used?"
