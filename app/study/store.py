"""Studies in the database: put a definition + stimulus set in (``sync_study``), read them back.

A study row keeps a snapshot of its definition; its conditions and stimuli (with the true leaders)
are rows of their own. Re-syncing an unchanged study only refreshes texts (title, consent, ...);
changing what participants see (conditions, numbers of trials, the stimulus set) is refused once
anyone has taken part, because it would mix two designs in one data set.

A condition row's ``algorithm`` column holds the condition's name: its algorithm's name in a
study without ``[factors]`` (as it always has), else the name of the combination
(``app.study.conditions``, e.g. ``ours/high-clutter``). What each condition shows (algorithm,
n_agents, clutter, seconds) is kept in the study's snapshot (``resolved.condition_specs``;
older snapshots: every condition is its algorithm with the study-wide settings).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.storage.models import Condition, Participant, Stimulus, Study
from app.study.conditions import ConditionSpec
from app.study.definition import StudyDefinition
from app.study.stimulus_set import StimulusSet

__all__ = ["StudyContext", "StudyRegistry", "resolve_conditions", "sync_study"]


@dataclass(frozen=True)
class StudyContext:
    """What a request needs to know about a study, read once and cached."""

    id: int
    slug: str
    definition: StudyDefinition
    seconds: float
    formats: tuple[str, ...]
    conditions: tuple[tuple[int, str], ...]
    media_dir: Path
    is_open: bool
    # What each condition shows, in the order of ``conditions``.
    specs: tuple[ConditionSpec, ...] = ()
    # Where the probe trials' records are (DATA_DIR/probe/<slug>; app.probe.storage); None for a
    # study synced without the data folder (the exports then leave the probe columns empty).
    probe_dir: Path | None = None

    def spec(self, condition_id: int) -> ConditionSpec:
        """The condition's algorithm, n_agents, clutter and seconds."""
        for (cid, _), spec in zip(self.conditions, self.specs, strict=True):
            if cid == condition_id:
                return spec
        raise KeyError(condition_id)

    def spec_named(self, name: str) -> ConditionSpec | None:
        # Called for every exported answer row: a dict, not a scan.
        by_name = self.__dict__.get("_specs_by_name")
        if by_name is None:
            by_name = {s.name: s for s in self.specs}
            object.__setattr__(self, "_specs_by_name", by_name)
        return by_name.get(name)

    def seconds_for(self, condition_id: int) -> float:
        """Length of the videos of a condition (the score's countdown runs over it)."""
        try:
            return self.spec(condition_id).seconds
        except KeyError:
            return self.seconds

    @property
    def agents_text(self) -> str:
        """The team sizes the videos show, for the participant's instructions ("6", "6 or 12")."""
        sizes = sorted({s.n_agents for s in self.specs}) or [self.definition.n_agents]
        return " or ".join(str(n) for n in sizes)

    @property
    def seconds_text(self) -> str:
        """The videos' lengths in seconds, for the instructions ("5", "5 or 10")."""
        lengths = sorted({s.seconds for s in self.specs}) or [self.seconds]
        return " or ".join(f"{v:g}" for v in lengths)

    @property
    def has_factors(self) -> bool:
        """Whether a condition is more than its algorithm (the study has ``[factors]``)."""
        return bool(self.definition.factors.varied)

    @property
    def title(self) -> str:
        return self.definition.title

    @property
    def within(self) -> bool:
        return self.definition.design == "within"

    @property
    def scored_trials(self) -> int:
        """Scored videos per participant (within subjects: every block's), catch trials included:
        the participant cannot tell them apart."""
        return self.definition.scored_trials(len(self.conditions)) + self.definition.catch_trials

    @property
    def blocks(self) -> int:
        """Blocks of scored videos per participant: one per condition within subjects, else 1."""
        return len(self.conditions) if self.within else 1

    @property
    def total_trials(self) -> int:
        return self.definition.demos + self.scored_trials

    @staticmethod
    def from_row(study: Study) -> StudyContext:
        resolved = study.definition["resolved"]
        definition = StudyDefinition.model_validate(study.definition["definition"])
        conditions = tuple((c.id, c.algorithm) for c in study.conditions)
        seconds = float(resolved["seconds"])
        stored = {c["name"]: ConditionSpec.from_dict(c) for c in resolved.get("condition_specs", [])}
        specs = tuple(stored.get(name) or ConditionSpec(name, name, definition.n_agents,
                                                        definition.video.clutter, seconds)
                      for _, name in conditions)
        return StudyContext(
            id=study.id, slug=study.slug, definition=definition, seconds=seconds,
            formats=tuple(resolved["formats"]), conditions=conditions,
            media_dir=Path(resolved["media_dir"]), is_open=study.is_open, specs=specs,
            probe_dir=Path(resolved["probe_dir"]) if resolved.get("probe_dir") else None)


def _algorithms(definition: StudyDefinition, stimuli: StimulusSet) -> tuple[str, ...]:
    if definition.conditions == "auto":
        if (definition.design == "within"
                and definition.condition_count(len(stimuli.algorithms)) < 2):
            raise ValueError(f"study {definition.name!r}: design: a within-subjects study needs at "
                             f"least two conditions; the stimulus set at {stimuli.root} has "
                             f"{', '.join(stimuli.algorithms)}")
        return stimuli.algorithms
    missing = [a for a in definition.conditions if a not in stimuli.algorithms]
    if missing:
        raise ValueError(
            f"study {definition.name!r}: the stimulus set at {stimuli.root} has no videos for "
            f"{', '.join(missing)} (it has {', '.join(stimuli.algorithms)}); rebuild it or change "
            f"the study's conditions")
    return tuple(definition.conditions)


def resolve_conditions(definition: StudyDefinition, stimuli: StimulusSet) -> tuple[ConditionSpec, ...]:
    """The study's conditions, checked against what the stimulus set holds for each."""
    algorithms = _algorithms(definition, stimuli)
    if not definition.factors.varied:
        # Plain conditions: the set-wide length (the set is what the videos are).
        return tuple(ConditionSpec(a, a, definition.n_agents, definition.video.clutter,
                                   stimuli.seconds, mode=definition.mode, video_name=a)
                     for a in algorithms)
    specs = definition.condition_specs(algorithms)
    if definition.video_specs(algorithms) is None:
        # Only the mode varies: a plain set holds every condition's episodes (by algorithm).
        return tuple(replace(s, seconds=stimuli.seconds) for s in specs)
    if not stimuli.has_factors:
        raise ValueError(
            f"study {definition.name!r} crosses its algorithms with [factors] "
            f"({', '.join(definition.factors.varied)}), but the stimulus set at {stimuli.root} was "
            f"built without them; rebuild it (remove the folder) or remove [factors]")
    held = stimuli.conditions
    for spec in specs:
        if len(spec.name) > 64:
            raise ValueError(f"study {definition.name!r}: condition name {spec.name!r} is longer "
                             f"than 64 characters; use shorter algorithm names")
        have = held.get(spec.video.name)
        if have is None:
            raise ValueError(
                f"study {definition.name!r}: the stimulus set at {stimuli.root} has no videos for "
                f"condition {spec.name} (it has {', '.join(held)}); rebuild it (remove the "
                f"folder) or change the study's conditions or [factors]")
        if ConditionSpec.from_dict(have) != spec.video:
            raise ValueError(
                f"study {definition.name!r}: condition {spec.name}: the stimulus set at "
                f"{stimuli.root} rendered it with {have}, the study wants {spec.video.as_dict()}; "
                f"rebuild it (remove the folder)")
    return specs


def _plan(definition: StudyDefinition, stimuli: StimulusSet,
          specs: tuple[ConditionSpec, ...]) -> dict[str, Any]:
    chosen = {}
    conditions = tuple(s.name for s in specs)
    for algorithm, spec in zip(conditions, specs, strict=True):
        demos = stimuli.of(spec.video.name, "demo")
        trials = stimuli.of(spec.video.name, "trial")
        pool = definition.pool_for(len(conditions))
        if len(demos) < definition.demos or len(trials) < pool:
            needs = f"{pool} (pool)" if definition.pool is not None else str(pool)
            if definition.design == "within" and definition.pool is None:
                needs += " (trials_per_block x conditions: no episode twice per participant)"
            raise ValueError(
                f"study {definition.name!r}: {algorithm} has {len(demos)} demo and {len(trials)} "
                f"trial videos in {stimuli.root}, the study needs {definition.demos} and "
                f"{needs}; rebuild the set or lower demos/trials/pool")
        if definition.design == "within" and definition.pool is not None:
            needed = definition.scored_trials(len(conditions))
            if definition.pool < needed:
                raise ValueError(
                    f"study {definition.name!r}: pool = {definition.pool} is smaller than "
                    f"trials_per_block x conditions = {needed}: a participant's blocks never show "
                    f"the same episode twice")
        chosen[algorithm] = [e.key for e in demos[:definition.demos] + trials[:pool]]
    plan: dict[str, Any] = {"conditions": list(conditions), "stimuli": chosen}
    if definition.catch_trials and definition.factors.varied:
        # Catch stimuli per condition, rendered like its videos.
        plan["catch"] = {}
        for name in conditions:
            catch = stimuli.catch_for(name)
            if len(catch) < definition.catch_trials:
                raise ValueError(
                    f"study {definition.name!r}: catch_trials = {definition.catch_trials}, but the "
                    f"stimulus set at {stimuli.root} has {len(catch)} catch stimuli for {name}; "
                    f"rebuild it (remove the folder) or lower catch_trials")
            plan["catch"][name] = [e.key for e in catch[:definition.catch_trials]]
    elif definition.catch_trials:  # plans without catch trials keep their fingerprints
        catch = stimuli.catch
        if len(catch) < definition.catch_trials:
            raise ValueError(
                f"study {definition.name!r}: catch_trials = {definition.catch_trials}, but the "
                f"stimulus set at {stimuli.root} has {len(catch)} catch stimuli; rebuild it "
                f"(remove the folder) or lower catch_trials")
        plan["catch"] = [e.key for e in catch[:definition.catch_trials]]
    if stimuli.clutter != "none":  # plans without clutter keep their fingerprints
        plan["clutter"] = stimuli.clutter
    if definition.factors.varied:  # plans of plain conditions keep their fingerprints
        plan["factors"] = [s.as_dict() for s in specs]
    if definition.mode != "watch":  # watch plans keep their fingerprints
        plan["mode"] = definition.mode
    if definition.design == "within":  # between-subjects plans keep their fingerprints
        plan["design"] = {"design": "within", "trials_per_block": definition.trials_per_block}
    return plan


def _fingerprint(plan: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(plan, sort_keys=True).encode()).hexdigest()[:16]


def sync_study(session: Session, definition: StudyDefinition, stimuli: StimulusSet,
               data_dir: Path | None = None) -> Study:
    """Create or update the study from its definition and stimulus set; returns the row.
    ``data_dir``: the site's data folder, where the probe trials' records go."""
    specs = resolve_conditions(definition, stimuli)
    conditions = tuple(s.name for s in specs)
    sizes = {e.n_agents for e in stimuli.entries if e.condition in conditions}
    if not definition.factors.varied and sizes != {definition.n_agents}:
        raise ValueError(f"study {definition.name!r} wants {definition.n_agents} agents; the "
                         f"stimulus set at {stimuli.root} has {sorted(sizes)}")
    if not definition.factors.varied and stimuli.clutter != definition.video.clutter:
        raise ValueError(
            f"study {definition.name!r}: video.clutter = {definition.video.clutter!r}, but the "
            f"stimulus set at {stimuli.root} was rendered with clutter {stimuli.clutter!r}; rebuild "
            f"it (remove the folder) or change video.clutter")
    plan = _plan(definition, stimuli, specs)
    fingerprint = _fingerprint(plan)
    snapshot = {
        "definition": definition.model_dump(mode="json"),
        "resolved": {"seconds": stimuli.seconds, "formats": list(stimuli.formats),
                     "media_dir": str(stimuli.media_dir.resolve()), "fingerprint": fingerprint,
                     "conditions": list(conditions),
                     "condition_specs": [s.as_dict() for s in specs]},
    }
    if data_dir is not None:
        snapshot["resolved"]["probe_dir"] = str((Path(data_dir) / "probe" / definition.name).resolve())
    study = session.scalar(select(Study).where(Study.slug == definition.name))
    if study is not None:
        if study.definition.get("resolved", {}).get("fingerprint") == fingerprint:
            study.title = definition.title
            study.definition = snapshot
            study.manifest_path = str((stimuli.root / "manifest.json").resolve())
            return study
        taken = session.scalar(select(func.count()).select_from(Participant)
                               .where(Participant.study_id == study.id))
        if taken:
            raise ValueError(
                f"study {definition.name!r} already has {taken} participants with other conditions "
                f"or videos; give the changed study a new name (the data of the two designs must "
                f"not mix)")
        session.execute(delete(Stimulus).where(Stimulus.study_id == study.id))
        session.execute(delete(Condition).where(Condition.study_id == study.id))
        session.flush()
        study.title = definition.title
        study.definition = snapshot
        study.manifest_path = str((stimuli.root / "manifest.json").resolve())
    else:
        study = Study(slug=definition.name, title=definition.title, definition=snapshot,
                      manifest_path=str((stimuli.root / "manifest.json").resolve()), is_open=True)
        session.add(study)
        session.flush()
    by_key = {e.key: e for e in stimuli.entries}
    for position, (algorithm, spec) in enumerate(zip(conditions, specs, strict=True)):
        condition = Condition(study_id=study.id, algorithm=algorithm, position=position)
        session.add(condition)
        session.flush()
        # A probe condition beside its watch twin names the same episodes under keys and tokens
        # of its own (the twin holds the originals; no media file answers to the probe row's).
        twin = spec.mode == "probe" and any(o.mode == "watch" and o.video.name == spec.video.name
                                            for o in specs)
        mark = _probe_variant if twin else str
        for key in plan["stimuli"][algorithm]:
            entry = by_key[key]
            session.add(Stimulus(
                study_id=study.id, condition_id=condition.id, stimulus_key=mark(entry.key),
                role=entry.role, index=entry.index, leader_label=entry.leader_label,
                labels=list(entry.labels), n_agents=entry.n_agents, seed=entry.seed,
                success=entry.success,
                question_token=mark(entry.token(next(iter(entry.question.values())))),
                review_token=mark(entry.token(next(iter(entry.review.values())))),
                poster_token=mark(entry.token(entry.poster)), formats=list(stimuli.formats)))
    # Catch stimuli of a plain set belong to no condition; their rows hang on the first one (a
    # stimulus row needs one) and every catch trial counts under the condition of the participant
    # (between subjects) or of the block it is shown in (within). A study with factors has catch
    # stimuli per condition, each row on its own condition.
    ids = dict(session.execute(select(Condition.algorithm, Condition.id)
                               .where(Condition.study_id == study.id)).all())
    first = ids[conditions[0]]
    catch_plan = plan.get("catch", [])
    placed = ([(ids[name], key) for name, keys in catch_plan.items() for key in keys]
              if isinstance(catch_plan, dict) else [(first, key) for key in catch_plan])
    for condition_id, key in placed:
        entry = by_key[key]
        session.add(Stimulus(
            study_id=study.id, condition_id=condition_id, stimulus_key=entry.key, role="catch",
            index=entry.index, leader_label=entry.leader_label, labels=list(entry.labels),
            n_agents=entry.n_agents, seed=entry.seed, success=entry.success,
            question_token=entry.token(next(iter(entry.question.values()))),
            review_token=entry.token(next(iter(entry.review.values()))),
            poster_token=entry.token(entry.poster), formats=list(stimuli.formats)))
    session.flush()
    session.refresh(study)
    return study


def _probe_variant(value: str) -> str:
    """A probe row's key or token: derived from the original, never equal to one."""
    return hashlib.sha256(f"probe:{value}".encode()).hexdigest()[:len(value)]


class StudyRegistry:
    """Study contexts by slug, loaded from the database on first use."""

    def __init__(self) -> None:
        self._by_slug: dict[str, StudyContext] = {}

    def get(self, session: Session, slug: str) -> StudyContext | None:
        found = self._by_slug.get(slug)
        if found is None:
            study = session.scalar(select(Study).where(Study.slug == slug))
            if study is None:
                return None
            found = StudyContext.from_row(study)
            self._by_slug[slug] = found
        return found

    def peek(self, slug: str) -> StudyContext | None:
        """The cached context, without touching the database."""
        return self._by_slug.get(slug)

    def forget(self, slug: str | None = None) -> None:
        if slug is None:
            self._by_slug.clear()
        else:
            self._by_slug.pop(slug, None)
