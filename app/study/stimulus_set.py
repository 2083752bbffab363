"""The one loader through which the site reads a stimulus set (``DIR/manifest.json`` + ``DIR/media``).

The manifest format is defined in ``training.render.manifest`` (written by ``training.render.stimuli``);
this module checks what the site relies on (format, schema version, every stimulus entry and every
media file it names) so that a broken set fails at start-up with a message, not in front of a
participant.

A set built for a study with ``[factors]`` lists its conditions (name, algorithm, n_agents,
clutter, seconds) and names each stimulus's condition; a plain set has one condition per
algorithm, named by it, with the set-wide n_agents, clutter and seconds (``StimulusSet.conditions``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from training.render.clip import CLUTTER_LEVELS, FORMATS, QUESTION, REVIEW, VERSIONS
from training.render.manifest import (
    CONDITION_FIELDS,
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    MEDIA_DIR,
    ROLES,
    SCHEMA_VERSION,
    ManifestError,
    is_media_name,
)

__all__ = ["StimulusEntry", "StimulusSet", "load_stimulus_set"]


@dataclass(frozen=True)
class StimulusEntry:
    key: str
    algorithm: str
    role: str
    index: int
    leader_label: int
    labels: tuple[int, ...]
    n_agents: int
    seed: int | None
    success: bool | None
    question: dict[str, str]   # format -> file name
    review: dict[str, str]
    poster: str
    # The condition's name: the algorithm in a plain set (None for its catch stimuli, which belong
    # to no condition); in a set with factors, the condition the stimulus was rendered for.
    condition: str | None = None

    @staticmethod
    def token(file_name: str) -> str:
        return file_name.split(".", 1)[0]


@dataclass(frozen=True)
class StimulusSet:
    root: Path
    manifest: dict[str, Any]
    entries: tuple[StimulusEntry, ...]

    @property
    def media_dir(self) -> Path:
        return self.root / MEDIA_DIR

    @property
    def algorithms(self) -> tuple[str, ...]:
        return tuple(self.manifest["algorithms"])

    @property
    def formats(self) -> tuple[str, ...]:
        return tuple(self.manifest["video"]["formats"])

    @property
    def clutter(self) -> str:
        """The distractor level the videos were rendered with (older manifests: ``"none"``)."""
        return str(self.manifest["video"].get("clutter", "none"))

    @property
    def seconds(self) -> float:
        return float(self.manifest["video"]["seconds"])

    @property
    def has_factors(self) -> bool:
        """Whether the set was built for conditions with factors (the manifest lists them)."""
        return "conditions" in self.manifest

    @property
    def conditions(self) -> dict[str, dict[str, Any]]:
        """Each condition's name, algorithm, n_agents, clutter and seconds, by name."""
        if self.has_factors:
            return {str(c["name"]): {"name": str(c["name"]), "algorithm": str(c["algorithm"]),
                                     "n_agents": int(c["n_agents"]), "clutter": str(c["clutter"]),
                                     "seconds": float(c["seconds"])}
                    for c in self.manifest["conditions"]}
        return {a: {"name": a, "algorithm": a, "n_agents": int(self.manifest.get("n_agents", 0) or
                                                               self._agents_of(a)),
                    "clutter": self.clutter, "seconds": self.seconds} for a in self.algorithms}

    def _agents_of(self, algorithm: str) -> int:
        return next((e.n_agents for e in self.entries if e.algorithm == algorithm), 0)

    @property
    def catch(self) -> list[StimulusEntry]:
        """The attention-check stimuli (manifest role ``catch``; older manifests have none)."""
        return sorted((e for e in self.entries if e.role == "catch"), key=lambda e: e.index)

    def catch_for(self, condition: str) -> list[StimulusEntry]:
        """A set with factors: the catch stimuli rendered like ``condition``'s videos."""
        return [e for e in self.catch if e.condition == condition]

    def of(self, condition: str, role: str) -> list[StimulusEntry]:
        """The demo or trial stimuli of a condition (a plain set: of an algorithm)."""
        return sorted((e for e in self.entries if e.condition == condition and e.role == role),
                      key=lambda e: e.index)


def _require(cond: bool, where: Path, message: str) -> None:
    if not cond:
        raise ManifestError(f"{where}: {message}")


def _listed(names: tuple[str, ...], last: str) -> str:
    """``a, b or c`` (``last`` = "or"): a message's list of the names the format allows."""
    return f"{', '.join(names[:-1])} {last} {names[-1]}"


def _entry(raw: dict[str, Any], where: Path, formats: tuple[str, ...], media: Path,
           conditions: dict[str, Any] | None) -> StimulusEntry:
    sid = raw.get("id", "?")
    here = f"stimulus {sid}"
    for key in ("id", "algorithm", "role", "index", "leader_label", "labels", "files"):
        _require(key in raw, where, f"{here} has no {key!r}")
    _require(raw["role"] in ROLES, where, f"{here}: role must be {_listed(ROLES, 'or')}")
    labels = tuple(int(x) for x in raw["labels"])
    n = int(raw.get("n_agents", len(labels)))
    _require(len(labels) == n and len(set(labels)) == n, where, f"{here}: labels must be {n} distinct numbers")
    _require(int(raw["leader_label"]) in labels, where, f"{here}: leader_label is not one of its labels")
    if conditions is None:
        condition = None if raw["role"] == "catch" else str(raw["algorithm"])
    else:
        condition = raw.get("condition")
        _require(condition in conditions, where, f"{here}: condition {condition!r} is not in the manifest's conditions")
        _require(int(conditions[condition]["n_agents"]) == n, where,
                 f"{here}: {n} agents, its condition {condition} has {conditions[condition]['n_agents']}")
    files = raw["files"]
    names: list[str] = []
    parts: dict[str, dict[str, str]] = {}
    for part in VERSIONS:
        _require(isinstance(files.get(part), dict), where, f"{here}: files.{part} missing")
        for fmt in formats:
            _require(fmt in files[part], where, f"{here}: files.{part} has no {fmt}")
        parts[part] = {fmt: str(files[part][fmt]) for fmt in formats}
        names += parts[part].values()
    _require(isinstance(files.get("poster"), str), where, f"{here}: files.poster missing")
    names.append(files["poster"])
    for name in names:
        _require(is_media_name(name), where, f"{here}: media file name {name!r} is not <16 hex>.<ext>")
        _require((media / name).is_file(), where, f"{here}: media file {media / name} is missing")
    q_tok = {StimulusEntry.token(v) for v in parts[QUESTION].values()}
    r_tok = {StimulusEntry.token(v) for v in parts[REVIEW].values()}
    p_tok = StimulusEntry.token(files["poster"])
    _require(len(q_tok) == 1 and len(r_tok) == 1, where,
             f"{here}: the question files (and the review files) must share one token")
    _require(len(q_tok | r_tok | {p_tok}) == 3, where,
             f"{here}: question, review and poster need three different tokens")
    return StimulusEntry(
        key=str(raw["id"]), algorithm=str(raw["algorithm"]), role=str(raw["role"]),
        index=int(raw["index"]), leader_label=int(raw["leader_label"]), labels=labels, n_agents=n,
        seed=raw.get("seed"), success=raw.get("success"), question=parts[QUESTION],
        review=parts[REVIEW], poster=str(files["poster"]), condition=condition)


def load_stimulus_set(root: str | Path) -> StimulusSet:
    """Read and check ``root/manifest.json`` (``root`` may also be the manifest itself)."""
    root = Path(root)
    path = root if root.name == MANIFEST_NAME else root / MANIFEST_NAME
    root = path.parent
    if not path.is_file():
        raise FileNotFoundError(f"no stimulus set at {root} ({MANIFEST_NAME} is missing)")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}: not valid JSON ({exc})") from exc
    _require(isinstance(manifest, dict) and manifest.get("format") == MANIFEST_FORMAT, path,
             f"not a {MANIFEST_FORMAT} manifest")
    _require(manifest.get("schema_version") == SCHEMA_VERSION, path,
             f"schema_version {manifest.get('schema_version')!r}; this site reads version {SCHEMA_VERSION}")
    for key in ("algorithms", "video", "stimuli", "demos", "trials"):
        _require(key in manifest, path, f"no {key!r}")
    formats = tuple(manifest["video"].get("formats", ()))
    _require(bool(formats) and set(formats) <= set(FORMATS), path, f"video.formats must list {' and/or '.join(FORMATS)}")
    _require(manifest["video"].get("clutter", "none") in CLUTTER_LEVELS, path,
             f"video.clutter must be {_listed(CLUTTER_LEVELS, 'or')}")
    conditions = None
    if "conditions" in manifest:
        raw_conditions = manifest["conditions"]
        _require(isinstance(raw_conditions, list) and bool(raw_conditions)
                 and all(isinstance(c, dict) and set(CONDITION_FIELDS) <= set(c) for c in raw_conditions), path,
                 f"conditions must list objects with {_listed(CONDITION_FIELDS, 'and')}")
        conditions = {str(c["name"]): c for c in raw_conditions}
        _require(len(conditions) == len(raw_conditions), path, "two conditions share a name")
        for c in raw_conditions:
            _require(c["algorithm"] in manifest["algorithms"] and c["clutter"] in CLUTTER_LEVELS
                     and float(c["seconds"]) > 0, path, f"condition {c['name']}: bad algorithm, clutter or seconds")
    entries = tuple(_entry(raw, path, formats, root / MEDIA_DIR, conditions) for raw in manifest["stimuli"])
    keys = [e.key for e in entries]
    _require(len(set(keys)) == len(keys), path, "two stimuli share an id")
    catch = manifest.get("catch", 0)
    for name in conditions or manifest["algorithms"]:
        counts = [("demo", manifest["demos"]), ("trial", manifest["trials"])]
        if conditions is not None:
            counts.append(("catch", catch))  # a set with factors: catch stimuli per condition
        for role, count in counts:
            have = sum(1 for e in entries if e.condition == name and e.role == role)
            _require(have == count, path, f"{name}: {have} {role} stimuli, manifest says {count}")
    if conditions is None:
        have = sum(1 for e in entries if e.role == "catch")
        _require(have == catch, path, f"{have} catch stimuli, manifest says {catch}")
    return StimulusSet(root=root, manifest=manifest, entries=entries)
