"""The site's typed view of a stimulus set (``DIR/manifest.json`` + ``DIR/media``), read through one loader.

The manifest's format and its validation live in ``training.render.manifest`` (shared with the
builder, ``training.render.stimuli``); ``load_stimulus_set`` has it check the manifest and every
media file it names, so that a broken set fails at start-up with a message, not in front of a
participant, then builds ``StimulusSet`` and its ``StimulusEntry``s from the validated manifest.

A set built for a study with ``[factors]`` lists its conditions (name, algorithm, n_agents,
clutter, seconds) and names each stimulus's condition; a plain set has one condition per
algorithm, named by it, with the set-wide n_agents, clutter and seconds (``StimulusSet.conditions``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from training.render.clip import QUESTION, REVIEW
from training.render.manifest import MEDIA_DIR, load_manifest, manifest_file, media_token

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
    seed: int
    success: bool
    question: dict[str, str]   # format -> file name
    review: dict[str, str]
    poster: str
    # The condition's name: the algorithm in a plain set (None for its catch stimuli, which belong
    # to no condition); in a set with factors, the condition the stimulus was rendered for.
    condition: str | None = None

    @staticmethod
    def token(file_name: str) -> str:
        return media_token(file_name)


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
        return {a: {"name": a, "algorithm": a, "n_agents": int(self.manifest["n_agents"]),
                    "clutter": self.clutter, "seconds": self.seconds} for a in self.algorithms}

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


def _entry(raw: dict[str, Any], formats: tuple[str, ...], has_factors: bool) -> StimulusEntry:
    """The typed view of one validated manifest entry."""
    if has_factors:
        condition = str(raw["condition"])
    else:
        condition = None if raw["role"] == "catch" else str(raw["algorithm"])
    files = raw["files"]
    return StimulusEntry(
        key=str(raw["id"]), algorithm=str(raw["algorithm"]), role=str(raw["role"]),
        index=int(raw["index"]), leader_label=int(raw["leader_label"]),
        labels=tuple(int(x) for x in raw["labels"]), n_agents=int(raw["n_agents"]),
        seed=int(raw["seed"]), success=bool(raw["success"]),
        question={fmt: str(files[QUESTION][fmt]) for fmt in formats},
        review={fmt: str(files[REVIEW][fmt]) for fmt in formats},
        poster=str(files["poster"]), condition=condition)


def load_stimulus_set(root: str | Path) -> StimulusSet:
    """Read and check ``root/manifest.json`` and its media files (``root`` may also be the manifest itself).

    Raises ManifestError (a ValueError) naming the file and what is wrong.
    """
    path = manifest_file(root)
    manifest = load_manifest(path, check_files=True)
    formats = tuple(manifest["video"]["formats"])
    has_factors = "conditions" in manifest
    entries = tuple(_entry(raw, formats, has_factors) for raw in manifest["stimuli"])
    return StimulusSet(root=path.parent, manifest=manifest, entries=entries)
