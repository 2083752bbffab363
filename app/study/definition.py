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

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from app.study.conditions import (
    FACTORS,
    ConditionSpec,
    Factors,
    StrictModel,
    TrialMode,
    condition_name,
)
from app.study.controllers import check_references, normalise_conditions, register_controllers
from app.study.parts import (
    Assignment,
    Completion,
    ComprehensionQuestion,
    Confidence,
    Consent,
    Question,
    ScoreRule,
    VideoSpec,
)

__all__ = ["Consent", "ScoreRule", "StudyDefinition", "load_study_definition"]

SLUG_PATTERN = r"^[a-z0-9][a-z0-9-]{0,62}$"


WATCH_DESCRIPTION = "Watch short videos of a robot team and guess which robot is the leader."
PROBE_DESCRIPTION = "Push a robot team with a disc, watch how it answers, and guess which robot is the leader."
MIXED_DESCRIPTION = "Watch a robot team, or push it with a disc, and guess which robot is the leader."


class StudyDefinition(StrictModel):
    name: str = Field(pattern=SLUG_PATTERN, description="URL slug of the study: /study/NAME.")
    title: str = Field(min_length=1, max_length=200, description="Title on the study's pages.")
    description: str = Field(WATCH_DESCRIPTION, description="One-line description on the landing "
                             "page (the default of a study with probe trials says so).")
    conditions: Literal["auto"] | tuple[str, ...] = Field(
        "auto", description="The algorithms (controllers) shown, a list of names; \"auto\": those "
        "of the authors' study (scripted_pd, zheng, naive, ours) that are bundled.")
    controllers: dict[str, str] = Field(
        default_factory=dict, description="Your own controllers: condition name = \"module:"
        "attribute\" (or a leaderid.controllers entry point, or a checkpoint path). A condition "
        "can also be given as { name = \"my-team\", controller = \"...\" } or as the reference "
        "itself (it is then named by a slug and a short hash); the study's record keeps the full "
        "reference (app.study.controllers).")
    demos: int = Field(3, ge=0, le=20, description="Practice videos before the scored ones (not "
                       "scored into totals).")
    trials: int = Field(50, ge=1, le=500, description="Scored videos per participant (between "
                        "subjects; a within-subjects study sets trials_per_block instead).")
    design: Literal["between", "within"] = Field(
        "between", description="between: one condition per participant (the authors' protocol); "
        "within: every condition, one block each, in a counterbalanced order.")
    trials_per_block: int | None = Field(None, ge=1, le=500, description="Within subjects: scored "
                                         "videos per condition block (one block per condition).")
    # A larger pool means two participants share only part of their videos, so a list of answers
    # passed on is of little use.
    pool: int | None = Field(None, ge=1, le=5000, description="Scored videos per condition to draw "
                             "each participant's trials from (unset: exactly trials, the same for "
                             "everyone in a condition, shuffled).")
    n_agents: int = Field(6, ge=2, le=20, description="Robots in each video (the team size).")
    mode: TrialMode = Field("watch", description="watch: the videos; probe: the team runs live on "
                            "the server and the participant pushes it with a probe disc before "
                            "naming the leader (a [factors] mode crosses the two).")
    catch_trials: int = Field(0, ge=0, le=50, description="Attention checks: extra scored videos in "
                              "which only the leader moves, mixed in at random places and reported "
                              "apart (catch.csv).")
    exclude_if_catch_failed: int | None = Field(
        None, ge=0, description="Exclude a participant who fails at least this many catch trials "
        "(unset: 1 when there are catch trials; 0: never exclude).")
    seed: int | None = Field(None, ge=0, description="Seed of the stimulus episodes (unset: a secret "
                             "random seed, kept in DATA_DIR/secrets.json; anyone who knows the seed "
                             "can compute every leader).")
    stimuli: Path | None = Field(None, description="An existing stimulus set (folder with "
                                 "manifest.json), relative to the study file; unset: "
                                 "DATA_DIR/stimuli/NAME.")
    video: VideoSpec = VideoSpec()
    factors: Factors = Factors()
    score: ScoreRule = ScoreRule()
    confidence: Confidence = Confidence()
    assignment: Assignment = Assignment()
    consent: Consent
    comprehension: tuple[ComprehensionQuestion, ...] = Field(
        (), description="Questions on the task a participant must answer right before starting.")
    questionnaire: tuple[Question, ...] = Field(min_length=1, description="The end questionnaire "
                                                "(at least one question).")
    completion: Completion = Completion()

    @model_validator(mode="before")
    @classmethod
    def _own_controllers(cls, data: Any) -> Any:
        return normalise_conditions(data)

    @model_validator(mode="after")
    def _register_controllers(self) -> StudyDefinition:
        register_controllers(self.conditions, self.controllers)
        return self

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
                shown = {k: v for k, v in combo.items() if k != "mode"}
                specs.append(ConditionSpec(
                    name=condition_name(algorithm, combo), algorithm=algorithm,
                    n_agents=int(combo.get("n_agents", self.n_agents)),
                    clutter=str(combo.get("clutter", self.video.clutter)),
                    seconds=float(combo.get("seconds", self.video.seconds)),
                    mode=str(combo.get("mode", self.mode)),
                    video_name=condition_name(algorithm, shown)))
        return tuple(specs)

    def video_specs(self, algorithms: tuple[str, ...] | list[str]) -> tuple[ConditionSpec, ...] | None:
        """The conditions the stimulus set is built for: ``condition_specs`` without the mode
        (watch and probe twins share their episodes); None when no other factor varies (a plain set)."""
        if not any(f != "mode" for f in self.factors.varied):
            return None
        seen: dict[str, ConditionSpec] = {}
        for spec in self.condition_specs(algorithms):
            seen.setdefault(spec.video.name, spec.video)
        return tuple(seen.values())

    @property
    def has_probe(self) -> bool:
        return self.mode == "probe" or "probe" in (self.factors.mode or ())

    @model_validator(mode="after")
    def _probe(self) -> StudyDefinition:
        if not self.has_probe:
            return self
        if "description" not in self.model_fields_set:
            mixed = "watch" in (self.factors.mode or ())
            object.__setattr__(self, "description", MIXED_DESCRIPTION if mixed else PROBE_DESCRIPTION)
        if self.video.clutter != "none" or (self.factors.clutter and set(self.factors.clutter) != {"none"}):
            raise ValueError("mode: probe trials draw the arena without distractor shapes; a study "
                             "with probe trials keeps clutter = \"none\"")
        if self.catch_trials:
            raise ValueError("catch_trials: probe trials have no catch trials yet; set "
                             "catch_trials = 0 in a study with probe trials")
        return self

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
        if self.assignment.replace_excluded and (self.catch_trials == 0 or self.exclude_if_catch_failed == 0):
            raise ValueError("[assignment] replace_excluded = true needs an exclusion rule to replace "
                             "by: catch_trials > 0 and exclude_if_catch_failed at least 1")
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
        top = ("n_agents", "mode")
        both = [f"{'' if f in top else 'video.'}{f}" for f in FACTORS
                if f in factors and (f in data if f in top else f in video)]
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
    try:
        check_references(definition.controllers)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if definition.stimuli is not None and not definition.stimuli.is_absolute():
        definition = definition.model_copy(update={"stimuli": (path.parent / definition.stimuli)})
    return definition
