"""A study's definition, read from a TOML (or YAML) file and checked with pydantic.

A definition names the study (its URL slug), its conditions (the algorithms, or ``"auto"``: those of
the authors' human study -- scripted_pd, zheng, naive, ours -- that are bundled when the stimulus set
is built), the numbers of demo
and scored trials, the video, the score rule, the confidence slider, the consent text and version,
the comprehension check, the end questionnaire and the completion code rule. See
``app/studies/default.toml`` for a commented example.

``design = "between"`` (the default, the authors' protocol) gives each participant one condition
and ``trials`` scored videos of it. ``design = "within"`` shows every participant every condition,
one block of ``trials_per_block`` scored videos per condition, in a counterbalanced order
(``app.participant.blocks``); such a study sets ``trials_per_block`` instead of ``trials``.

A ``[factors]`` table crosses the algorithms with team sizes, clutter levels and video lengths;
how conditions are then made and named is ``app.study.conditions``.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from app.study.conditions import (
    FACTORS,
    ClutterLevel,
    ConditionSpec,
    Factors,
    StrictModel,
    condition_name,
)

__all__ = ["StudyDefinition", "ScoreRule", "load_study_definition"]

SLUG_PATTERN = r"^[a-z0-9][a-z0-9-]{0,62}$"


class VideoSpec(StrictModel):
    seconds: float = Field(5.0, gt=0, le=60)
    fps: int = Field(30, ge=1, le=120)
    size: int = Field(480, ge=32, le=2048)
    # MP4/H.264 plays in every browser participants use; WebM/VP9 too only when a study asks for
    # it (it doubles the videos to build before the first start).
    formats: tuple[Literal["webm", "mp4"], ...] = Field(("mp4",), min_length=1)
    # Distractor shapes drawn into the videos (the same ones in a stimulus's question and review
    # video); "none" is the authors' protocol.
    clutter: ClutterLevel = "none"


class ScoreRule(StrictModel):
    """Points for a correct answer from the time left on the countdown; a wrong answer scores 0.

    ``rounding="ceil"`` is the authors' countdown in whole seconds: the counter starts at
    ``max_points`` and drops by ``max_points / seconds`` at each whole second of video watched, so
    stopping at 0.4 s gives 100 and at 4.6 s gives 20 (5-s video), and 0 once the video has ended.
    ``"floor"`` counts only whole seconds still ahead; ``"exact"`` is proportional to the time left.
    ``grace_seconds`` is how far the browser's reported stop may run ahead of the server's own clock
    (network and video start-up) before the server's clock is used instead.
    """

    max_points: int = Field(100, ge=1, le=10_000)
    rounding: Literal["ceil", "floor", "exact"] = "ceil"
    grace_seconds: float = Field(1.0, ge=0, le=10)

    def points(self, correct: bool, time_left: float, seconds: float) -> int:
        if not correct:
            return 0
        left = min(max(time_left, 0.0), seconds)
        per_second = self.max_points / seconds
        if self.rounding == "exact":
            return int(round(per_second * left))
        # Tolerate float noise so that 4.0000001 s watched still counts as 4 s.
        whole = math.floor(left + 1e-6) if self.rounding == "floor" else math.ceil(left - 1e-6)
        return int(round(per_second * max(whole, 0)))


class Confidence(StrictModel):
    min: int = 0
    max: int = 100
    start: int = 50
    label: str = "How sure are you?"
    # The authors' protocol takes the slider as it is (Submit works at the start value); with
    # require_move the participant must move it first. Whether it was moved is stored either way.
    require_move: bool = False

    @model_validator(mode="after")
    def _ordered(self) -> Confidence:
        if not self.min <= self.start <= self.max or self.min >= self.max:
            raise ValueError("confidence needs min < max and min <= start <= max")
        return self


class Assignment(StrictModel):
    participants_per_condition: int | None = Field(30, ge=1)
    active_minutes: float = Field(30.0, gt=0)


class Consent(StrictModel):
    version: str = Field(min_length=1, max_length=64)
    text: str = Field(min_length=1)

    @property
    def paragraphs(self) -> list[str]:
        """The text as the consent page shows it: a blank line ends a paragraph and a single line break
        is the study file's wrapping (a TOML text wrapped at any width reads as running prose)."""
        blocks = re.split(r"\n[ \t]*\n", self.text.strip())
        return [" ".join(line.strip() for line in block.splitlines() if line.strip()) for block in blocks if block.strip()]


class ComprehensionQuestion(StrictModel):
    key: str = Field(pattern=r"^[a-z0-9_]{1,32}$")
    question: str
    options: tuple[str, ...] = Field(min_length=2)
    answer: int = Field(ge=0)

    @model_validator(mode="after")
    def _answer_in_range(self) -> ComprehensionQuestion:
        if self.answer >= len(self.options):
            raise ValueError(f"comprehension question {self.key!r}: answer {self.answer} is not an "
                             f"index of its {len(self.options)} options")
        return self


class Question(StrictModel):
    key: str = Field(pattern=r"^[a-z0-9_]{1,32}$")
    question: str
    required: bool = True
    max_length: int = Field(2000, ge=1, le=20_000)


class Completion(StrictModel):
    """The code shown at the end: a random code per participant (MTurk, direct), and the Prolific
    study's fixed completion code for the Prolific redirect (set it from Prolific's study page)."""

    prefix: str = Field("", max_length=16)
    length: int = Field(10, ge=6, le=32)
    prolific_code: str | None = Field(None, pattern=r"^[A-Za-z0-9_-]{1,64}$")


class StudyDefinition(StrictModel):
    name: str = Field(pattern=SLUG_PATTERN)
    title: str = Field(min_length=1, max_length=200)
    description: str = "Watch short videos of a robot team and guess which robot is the leader."
    conditions: Literal["auto"] | tuple[str, ...] = "auto"
    demos: int = Field(3, ge=0, le=20)
    trials: int = Field(50, ge=1, le=500)
    design: Literal["between", "within"] = "between"
    # Within subjects: scored videos per condition block (one block per condition).
    trials_per_block: int | None = Field(None, ge=1, le=500)
    # Scored videos per condition to draw each participant's ``trials`` from (None: exactly
    # ``trials``, the same videos for everyone in a condition, in a shuffled order). A larger pool
    # means two participants share only part of their videos, so a list of answers passed on is
    # of little use; the stimulus set must hold ``pool`` trial videos per condition.
    pool: int | None = Field(None, ge=1, le=5000)
    n_agents: int = Field(6, ge=2, le=20)
    # Attention checks: this many extra scored videos whose leader is unmistakable (only it moves),
    # mixed in among the scored ones at random places (within subjects: across the blocks, each
    # shown with the settings of the block it falls in); reported apart from the conditions.
    catch_trials: int = Field(0, ge=0, le=50)
    # Exclude a participant who fails (answers wrongly) at least this many catch trials; default
    # 1 when there are catch trials; 0 never excludes (the catch results are still reported).
    exclude_if_catch_failed: int | None = Field(None, ge=0)
    seed: int | None = Field(None, ge=0)  # None: a secret random seed (app.study.seeds)
    stimuli: Path | None = None
    video: VideoSpec = VideoSpec()
    # Factors crossed with the algorithms (app.study.conditions); empty: a condition is an algorithm.
    factors: Factors = Factors()
    score: ScoreRule = ScoreRule()
    confidence: Confidence = Confidence()
    assignment: Assignment = Assignment()
    consent: Consent
    comprehension: tuple[ComprehensionQuestion, ...] = ()
    questionnaire: tuple[Question, ...] = Field(min_length=1)
    completion: Completion = Completion()

    @field_validator("conditions")
    @classmethod
    def _conditions(cls, value: str | tuple[str, ...]) -> str | tuple[str, ...]:
        if isinstance(value, tuple):
            if not value:
                raise ValueError("conditions: give at least one algorithm, or \"auto\"")
            if len(set(value)) != len(value):
                raise ValueError("conditions: an algorithm is listed twice")
        return value

    def condition_count(self, n_algorithms: int) -> int:
        """Conditions the study has with ``n_algorithms`` algorithms: times every factor's levels."""
        return n_algorithms * self.factors.combinations

    def condition_specs(self, algorithms: tuple[str, ...] | list[str]) -> tuple[ConditionSpec, ...]:
        """Every condition: algorithm by algorithm, then each factor's levels in the order the
        file lists them, the factors taken as n_agents, clutter, seconds (seconds varying
        fastest); named as ``app.study.conditions`` says."""
        varied = self.factors.varied
        combos: list[dict[str, Any]] = [{}]
        for factor, levels in varied.items():
            combos = [{**c, factor: level} for c in combos for level in levels]
        specs = []
        for algorithm in algorithms:
            for combo in combos:
                specs.append(ConditionSpec(
                    name=condition_name(algorithm, combo), algorithm=algorithm,
                    n_agents=int(combo.get("n_agents", self.n_agents)),
                    clutter=str(combo.get("clutter", self.video.clutter)),
                    seconds=float(combo.get("seconds", self.video.seconds))))
        return tuple(specs)

    @model_validator(mode="after")
    def _design(self) -> StudyDefinition:
        if self.design == "between":
            if self.trials_per_block is not None:
                raise ValueError("trials_per_block: only a within-subjects study (design = "
                                 "\"within\") has blocks; a between-subjects study sets trials")
            return self
        if self.trials_per_block is None:
            raise ValueError("trials_per_block: a within-subjects study (design = \"within\") "
                             "needs the number of scored videos per condition block")
        if isinstance(self.conditions, tuple):
            count = self.condition_count(len(self.conditions))
            if count < 2:
                raise ValueError("design: a within-subjects study needs at least two conditions")
            needed = self.trials_per_block * count
            if self.pool is not None and self.pool < needed:
                raise ValueError(
                    f"pool = {self.pool} is smaller than trials_per_block x conditions = {needed}: "
                    f"a participant's blocks never show the same episode twice, so every "
                    f"condition needs {needed} different scored videos")
        return self

    @model_validator(mode="after")
    def _catch(self) -> StudyDefinition:
        if self.catch_trials == 0:
            if self.exclude_if_catch_failed not in (None, 0):
                raise ValueError("exclude_if_catch_failed: the study has no catch trials "
                                 "(catch_trials = 0), so no one can fail one")
            return self
        if self.exclude_if_catch_failed is not None and self.exclude_if_catch_failed > self.catch_trials:
            raise ValueError(f"exclude_if_catch_failed = {self.exclude_if_catch_failed} is more than "
                             f"catch_trials = {self.catch_trials}: no participant could be excluded")
        return self

    @property
    def catch_rule(self) -> int:
        """Failed catch trials that exclude a participant (0: no exclusion)."""
        if self.catch_trials == 0:
            return 0
        return 1 if self.exclude_if_catch_failed is None else self.exclude_if_catch_failed

    @model_validator(mode="after")
    def _pool_holds_the_trials(self) -> StudyDefinition:
        if self.design == "within":
            return self
        if self.pool is not None and self.pool < self.trials:
            raise ValueError(f"pool = {self.pool} is smaller than trials = {self.trials}: the pool "
                             f"is what each participant's {self.trials} scored videos are drawn from")
        return self

    @property
    def pool_size(self) -> int:
        """Scored videos per condition in the study (``pool``, or ``trials`` without one); for a
        within-subjects study see ``pool_for``."""
        return self.pool if self.pool is not None else self.trials

    def pool_for(self, n_conditions: int) -> int:
        """Scored videos each condition needs with ``n_conditions`` conditions: within subjects
        at least ``trials_per_block`` per block, from different episodes in every block."""
        if self.design == "between":
            return self.pool_size
        return self.pool if self.pool is not None else self.scored_trials(n_conditions)

    def scored_trials(self, n_conditions: int) -> int:
        """Scored videos per participant: ``trials``, or one block per condition."""
        if self.design == "between":
            return self.trials
        assert self.trials_per_block is not None
        return self.trials_per_block * n_conditions

    def stimuli_dir(self, default_root: Path) -> Path:
        """Folder of the stimulus set: ``stimuli`` if given, else ``default_root/<name>``."""
        return self.stimuli if self.stimuli is not None else default_root / self.name


def _read(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    if path.suffix in (".yaml", ".yml"):
        import yaml

        data = yaml.safe_load(text)
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a study definition is a table of settings")
    return data


def load_study_definition(path: str | Path) -> StudyDefinition:
    """Read and check a study file; relative ``stimuli`` paths are relative to the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no study definition at {path}")
    data = _read(path)
    factors = data.get("factors")
    if isinstance(factors, dict):
        # Checked on the file, not the model: a stored snapshot holds every setting.
        video = data.get("video") if isinstance(data.get("video"), dict) else {}
        both = [f"{'' if f == 'n_agents' else 'video.'}{f}" for f in FACTORS
                if f in factors and (f in data if f == "n_agents" else f in video)]
        if both:
            raise ValueError(f"{path}: factors: {', '.join(both)} is set study-wide and listed in "
                             f"[factors]; a factor's levels are in [factors] only (remove the "
                             f"study-wide one)")
    if data.get("design") == "within" and "trials" in data:
        raise ValueError(f"{path}: trials: a within-subjects study (design = \"within\") sets "
                         f"trials_per_block, the scored videos of each condition's block, not trials")
    try:
        definition = StudyDefinition.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in err['loc']) or 'file'}: {err['msg']}" for err in exc.errors())
        raise ValueError(f"{path}: {problems}") from None
    if definition.stimuli is not None and not definition.stimuli.is_absolute():
        definition = definition.model_copy(update={"stimuli": (path.parent / definition.stimuli)})
    return definition
