"""The stimulus manifest's format (``DIR/manifest.json``) and its one validation, for the builder and the site.

A manifest (format ``"leaderid-stimuli"``, schema 1) names the set's seed, team size, demos,
trials and catch stimuli per algorithm, the video settings (fps, seconds, size, formats,
clutter), optionally the conditions of a study with factors, and every stimulus: its id, place
(algorithm, role, index, condition), episode seed, display numbers, leader, goal, success and
media files (``DIR/media/<16 hex>.webm|mp4|png``, opaque tokens alone; a stimulus's question files
share one token, its review files another, its poster a third).

Older manifests still read: without ``catch`` (no catch stimuli) and without ``video.clutter``
(``"none"``). ``load_manifest`` refuses anything else that is wrong, with a message naming the
file, the fault and what is allowed; ``leaderid stimuli check`` and the site's loader both use it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from training.render.clip import CLUTTER_LEVELS, FORMATS, QUESTION, REVIEW, VERSIONS

__all__ = ["MANIFEST_FORMAT", "SCHEMA_VERSION", "MANIFEST_NAME", "MEDIA_DIR", "ROLES", "CATCH_CONTROLLER",
           "CONDITION_FIELDS", "ManifestError", "manifest_file", "media_dir", "is_media_name", "media_token",
           "load_manifest"]

MANIFEST_FORMAT = "leaderid-stimuli"
SCHEMA_VERSION = 1
MANIFEST_NAME = "manifest.json"
MEDIA_DIR = "media"
ROLES = ("demo", "trial", "catch")
CATCH_CONTROLLER = "leader_only"
CONDITION_FIELDS = ("name", "algorithm", "n_agents", "clutter", "seconds")
"""What every condition of a set with factors states."""
_HEX16 = re.compile(r"^[0-9a-f]{16}$")
_MEDIA_NAME = re.compile(r"[0-9a-f]{16}\.(webm|mp4|png)")


class ManifestError(ValueError):
    """A stimulus manifest is missing, corrupt, of another format or inconsistent (or, for the site,
    a set it cannot use); the message says what is wrong."""


def manifest_file(path: str | Path) -> Path:
    """A set's manifest: ``DIR/manifest.json`` for a set folder ``DIR``, else ``path`` itself."""
    path = Path(path)
    return path if path.name == MANIFEST_NAME or path.is_file() else path / MANIFEST_NAME


def media_dir(manifest_path: str | Path) -> Path:
    """The folder holding a manifest's media files (``DIR/media`` for ``DIR`` or ``DIR/manifest.json``)."""
    return manifest_file(manifest_path).parent / MEDIA_DIR


def load_manifest(path: str | Path, *, check_files: bool = False) -> dict[str, Any]:
    """Read and validate a stimulus manifest (``DIR`` or ``DIR/manifest.json``).

    Raises ManifestError (a ValueError) saying what is wrong. With ``check_files`` every media file
    it names must exist in ``DIR/media``.
    """
    path = manifest_file(path)
    if not path.is_file():
        raise ManifestError(f"{path}: no stimulus manifest there; build one with `leaderid stimuli build --out DIR`")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ManifestError(f"{path}: not a readable manifest (truncated or corrupt?): {exc}") from exc
    try:
        _validate(data)
        if check_files:
            _check_files(data, path.parent / MEDIA_DIR)
    except ManifestError as exc:
        raise ManifestError(f"{path}: {exc}") from None
    return data


def is_media_name(name: Any, ext: str | None = None) -> bool:
    """Whether ``name`` is a media file's name, ``<16 hex>.webm|mp4|png`` (with ``ext``: that one)."""
    match = _MEDIA_NAME.fullmatch(name) if isinstance(name, str) else None
    return match is not None and ext in (None, match.group(1))


def media_token(name: str) -> str:
    """A media file's token: its name without the extension."""
    return name.split(".", 1)[0]


def _file_names(stimulus: dict[str, Any]) -> list[str]:
    """Every media file a stimulus entry names: its question and review videos, then its poster."""
    files = stimulus["files"]
    return [*files[QUESTION].values(), *files[REVIEW].values(), files["poster"]]


def _need(cond: bool, message: str) -> None:
    if not cond:
        raise ManifestError(message)


def _listed(names: tuple[str, ...], last: str) -> str:
    """``a, b or c`` (``last`` = "or"): a message's list of the names the format allows."""
    return f"{', '.join(names[:-1])} {last} {names[-1]}"


def _is_int(value: Any, low: int = 0) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _is_positive(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and value > 0


def _check_files(data: dict[str, Any], media: Path) -> None:
    """Every media file the (validated) manifest names is in ``media``."""
    names = [name for s in data["stimuli"] for name in _file_names(s)]
    missing = [name for name in names if not (media / name).is_file()]
    _need(not missing, f"{len(missing)} of {len(names)} media files missing from {media} "
                       f"(e.g. {', '.join(missing[:3])}); rebuild with the same settings to restore them")


def _validate(data: Any) -> None:
    got = data.get("format") if isinstance(data, dict) else type(data).__name__
    _need(isinstance(data, dict) and got == MANIFEST_FORMAT, f"not a {MANIFEST_FORMAT} manifest (format {got!r})")
    _need(data.get("schema_version") == SCHEMA_VERSION,
          f"schema_version {data.get('schema_version')!r}; this leaderid reads version {SCHEMA_VERSION}")
    _validate_settings(data)
    stimuli = data.get("stimuli")
    _need(isinstance(stimuli, list), "'stimuli' must be a list")
    conditions = _validate_conditions(data)
    seen_ids: set[str] = set()
    seen_files: set[str] = set()
    places: dict[tuple[str, str], list[int]] = {}
    for k, s in enumerate(stimuli):
        _need(isinstance(s, dict), f"stimulus {k} must be an object")
        _need(isinstance(s.get("id"), str) and bool(_HEX16.match(s["id"])),
              f"stimulus {k}: id must be 16 hex digits, got {s.get('id')!r}")
        _need(s["id"] not in seen_ids, f"stimulus {k}: id {s['id']} appears twice")
        seen_ids.add(s["id"])
        _validate_stimulus(s, data, conditions)
        for name in _file_names(s):
            _need(name not in seen_files, f"stimulus {s['id']}: file {name} is named twice in the manifest")
            seen_files.add(name)
        places.setdefault((s.get("condition", s["algorithm"]), s["role"]), []).append(s["index"])
    _validate_counts(data, conditions, places)


def _validate_settings(data: dict[str, Any]) -> None:
    """The set-wide numbers, algorithms and video settings."""
    for key in ("seed", "demos", "trials"):
        _need(_is_int(data.get(key)), f"{key!r} must be an integer >= 0, got {data.get(key)!r}")
    _need(_is_int(data.get("catch", 0)), f"'catch' must be an integer >= 0, got {data.get('catch')!r}")
    _need(_is_int(data.get("n_agents"), 2), f"'n_agents' must be an integer >= 2, got {data.get('n_agents')!r}")
    algorithms = data.get("algorithms")
    _need(isinstance(algorithms, list) and algorithms and all(isinstance(a, str) and a for a in algorithms)
          and len(set(algorithms)) == len(algorithms), f"'algorithms' must be a list of distinct names, got {algorithms!r}")
    video = data.get("video")
    _need(isinstance(video, dict), "'video' must be an object with fps, seconds, size, formats")
    _need(_is_int(video.get("fps"), 1) and _is_int(video.get("size"), 1) and _is_positive(video.get("seconds")),
          f"'video' needs integer fps and size and positive seconds, got {video!r}")
    formats = video.get("formats")
    _need(isinstance(formats, list) and formats and all(f in FORMATS for f in formats) and len(set(formats)) == len(formats),
          f"video.formats must list {' and/or '.join(FORMATS)} (each once), got {formats!r}")
    _need(video.get("clutter", "none") in CLUTTER_LEVELS,
          f"video.clutter must be {_listed(CLUTTER_LEVELS, 'or')}, got {video.get('clutter')!r}")


def _validate_conditions(data: dict[str, Any]) -> dict[str, dict[str, Any]] | None:
    """The manifest's conditions by name (a set with factors), or None (a plain set)."""
    if "conditions" not in data:
        return None
    raw = data["conditions"]
    _need(isinstance(raw, list) and raw, "'conditions' must be a non-empty list")
    algorithms = data["algorithms"]
    found: dict[str, dict[str, Any]] = {}
    for c in raw:
        _need(isinstance(c, dict) and set(CONDITION_FIELDS) <= set(c),
              f"condition {c!r} must state {_listed(CONDITION_FIELDS, 'and')}")
        _need(isinstance(c["name"], str) and c["name"], f"condition {c!r} needs a name")
        _need(c["name"] not in found, f"condition {c['name']!r} appears twice")
        _need(c["algorithm"] in algorithms, f"condition {c['name']}: algorithm {c['algorithm']!r} is not among {algorithms}")
        _need(_is_int(c["n_agents"], 2), f"condition {c['name']}: n_agents must be an integer >= 2")
        _need(c["clutter"] in CLUTTER_LEVELS, f"condition {c['name']}: clutter must be {_listed(CLUTTER_LEVELS, 'or')}")
        _need(_is_positive(c["seconds"]), f"condition {c['name']}: seconds must be positive")
        found[c["name"]] = c
    return found


def _validate_stimulus(s: dict[str, Any], data: dict[str, Any], conditions: dict[str, dict[str, Any]] | None) -> None:
    """One stimulus entry (its id already checked): place, team, numbers, episode and media files."""
    where = f"stimulus {s['id']}"
    algorithms = data["algorithms"]
    _need(s.get("role") in ROLES, f"{where}: role must be {_listed(ROLES, 'or')}, got {s.get('role')!r}")
    if s["role"] == "catch":
        _need(s.get("algorithm") == CATCH_CONTROLLER,
              f"{where}: a catch stimulus has algorithm {CATCH_CONTROLLER!r}, got {s.get('algorithm')!r}")
    else:
        _need(s.get("algorithm") in algorithms, f"{where}: algorithm {s.get('algorithm')!r} is not among {algorithms}")
    _need(_is_int(s.get("index")), f"{where}: index must be an integer >= 0")
    n_agents = data["n_agents"]
    if conditions is not None:
        condition = conditions.get(s["condition"]) if isinstance(s.get("condition"), str) else None
        _need(condition is not None, f"{where}: condition {s.get('condition')!r} is not among {list(conditions)}")
        _need(s["role"] == "catch" or condition["algorithm"] == s["algorithm"],
              f"{where}: algorithm {s['algorithm']!r} is not its condition's {condition['algorithm']!r}")
        n_agents = condition["n_agents"]
    else:
        _need("condition" not in s, f"{where}: names a condition, but the manifest lists none")
    _need(s.get("n_agents") == n_agents, f"{where}: n_agents {s.get('n_agents')!r} differs from the {n_agents} expected")
    labels = s.get("labels")
    _need(isinstance(labels, list) and len(labels) == n_agents and all(_is_int(v, 1) for v in labels)
          and len(set(labels)) == len(labels), f"{where}: labels must be {n_agents} distinct integers >= 1")
    _need(s.get("leader_label") in labels,
          f"{where}: leader_label is not one of its labels ({s.get('leader_label')!r} not in {labels})")
    _need(_is_int(s.get("seed")), f"{where}: seed must be an integer >= 0")
    goal = s.get("goal")
    _need(isinstance(goal, list) and len(goal) == 2 and all(isinstance(v, int | float) and not isinstance(v, bool) for v in goal),
          f"{where}: goal must be [x, y]")
    _need(isinstance(s.get("success"), bool), f"{where}: success must be true or false")
    _validate_files(s.get("files"), data["video"]["formats"], where)


def _validate_files(files: Any, formats: list[str], where: str) -> None:
    """A stimulus's ``files``: one question and one review video per format and a poster, by token."""
    _need(isinstance(files, dict), f"{where}: files must be an object")
    for version in VERSIONS:
        entry = files.get(version)
        _need(isinstance(entry, dict) and set(entry) == set(formats),
              f"{where}: files.{version} must name one file for each of {formats}")
        for fmt, name in entry.items():
            _need(is_media_name(name, fmt), f"{where}: files.{version}.{fmt} {name!r} is not <16 hex>.{fmt}")
    poster = files.get("poster")
    _need(is_media_name(poster, "png"), f"{where}: files.poster {poster!r} is not <16 hex>.png")
    question = {media_token(name) for name in files[QUESTION].values()}
    review = {media_token(name) for name in files[REVIEW].values()}
    _need(len(question) == 1 and len(review) == 1, f"{where}: the question files (and the review files) must share one token")
    _need(len(question | review | {media_token(poster)}) == 3, f"{where}: question, review and poster need three different tokens")


def _validate_counts(data: dict[str, Any], conditions: dict[str, Any] | None,
                     places: dict[tuple[str, str], list[int]]) -> None:
    """Each condition (a plain set: algorithm) has demos 0.., trials 0.. and catch stimuli 0.. as stated."""
    catch = data.get("catch", 0)
    if conditions is not None:  # a set with factors: catch stimuli per condition
        expected = [(f"{name} {role}", (name, role), count) for name in conditions
                    for role, count in (("demo", data["demos"]), ("trial", data["trials"]), ("catch", catch))]
    else:
        expected = [(f"{algorithm} {role}", (algorithm, role), count) for algorithm in data["algorithms"]
                    for role, count in (("demo", data["demos"]), ("trial", data["trials"]))]
        expected.append(("catch", (CATCH_CONTROLLER, "catch"), catch))
    for label, place, count in expected:
        got = sorted(places.get(place, []))
        _need(got == list(range(count)), f"{label} stimuli: indices {got}, manifest says {count} "
                                         f"({f'0..{count - 1}' if count else 'none'})")
