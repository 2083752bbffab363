"""The tables of a study file below its top level: ``[video]``, ``[score]``, ``[confidence]``,
``[assignment]``, ``[consent]``, ``[[comprehension]]``, ``[[questionnaire]]`` and ``[completion]``.

Each key's ``description`` is what the generated reference (``leaderid docs reference``) prints
beside the type, default and bounds that the same ``Field`` enforces, so the page and the check
cannot drift apart.
"""

from __future__ import annotations

import math
import re
from typing import Literal

from pydantic import Field, model_validator

from app.study.conditions import ClutterLevel, StrictModel

__all__ = ["Assignment", "Completion", "ComprehensionQuestion", "Confidence", "Consent", "Question",
           "ScoreRule", "VideoSpec"]

KEY_PATTERN = r"^[a-z0-9_]{1,32}$"


class VideoSpec(StrictModel):
    """How the videos are rendered (every condition's, unless ``[factors]`` varies a setting)."""

    seconds: float = Field(5.0, gt=0, le=60, description="Length of each video; the score's "
                           "countdown runs over it.")
    fps: int = Field(30, ge=1, le=120, description="Frames per second of the videos.")
    size: int = Field(480, ge=32, le=2048, description="Width and height of the videos in pixels.")
    # MP4/H.264 plays in every browser participants use; WebM/VP9 too only when a study asks for
    # it (it doubles the videos to build before the first start).
    formats: tuple[Literal["webm", "mp4"], ...] = Field(
        ("mp4",), min_length=1, description="Video formats to build: mp4 (H.264, plays everywhere); "
        "adding webm (VP9) doubles the videos to build.")
    clutter: ClutterLevel = Field("none", description="Distractor shapes drawn into the videos (the "
                                  "same in a stimulus's question and review video); none is the "
                                  "authors' protocol.")


class ScoreRule(StrictModel):
    """Points for a correct answer from the time left on the countdown; a wrong answer scores 0.

    ``rounding="ceil"`` is the authors' countdown in whole seconds: the counter starts at
    ``max_points`` and drops by ``max_points / seconds`` at each whole second of video watched, so
    stopping at 0.4 s gives 100 and at 4.6 s gives 20 (5-s video), and 0 once the video has ended.
    ``"floor"`` counts only whole seconds still ahead; ``"exact"`` is proportional to the time left.
    ``grace_seconds`` is how far the browser's reported stop may run ahead of the server's own clock
    (network and video start-up) before the server's clock is used instead.
    """

    max_points: int = Field(100, ge=1, le=10_000, description="Points of a correct answer at once; "
                            "the counter drops from here as the video plays.")
    rounding: Literal["ceil", "floor", "exact"] = Field(
        "ceil", description="ceil: the authors' countdown in whole seconds; floor: only whole "
        "seconds still ahead count; exact: proportional to the time left.")
    grace_seconds: float = Field(1.0, ge=0, le=10, description="How far the browser's reported stop "
                                 "may run ahead of the server's clock before the server's is used.")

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
    min: int = Field(0, description="Left end of the confidence slider.")
    max: int = Field(100, description="Right end of the confidence slider.")
    start: int = Field(50, description="Where the slider starts on each trial.")
    label: str = Field("How sure are you?", description="The slider's label.")
    # The authors' protocol takes the slider as it is (Submit works at the start value); with
    # require_move the participant must move it first. Whether it was moved is stored either way.
    require_move: bool = Field(False, description="true: Submit waits until the slider was moved; "
                               "whether it was moved is stored either way.")

    @model_validator(mode="after")
    def _ordered(self) -> Confidence:
        if not self.min <= self.start <= self.max or self.min >= self.max:
            raise ValueError("confidence needs min < max and min <= start <= max")
        return self


class Assignment(StrictModel):
    participants_per_condition: int | None = Field(
        30, ge=1, description="The study stops taking people once every condition has this many "
        "(completed or active).")
    active_minutes: float = Field(30.0, gt=0, description="How long a started session holds its "
                                  "place after its last activity.")
    # Kept by the recruitment work (issue 41): the rule that checks it is StudyDefinition._catch.
    replace_excluded: bool = Field(False, description="true: a participant the catch-trial rule "
                                   "excludes does not hold a place, so the study takes a replacement "
                                   "(needs catch_trials and exclude_if_catch_failed >= 1).")


class Consent(StrictModel):
    version: str = Field(min_length=1, max_length=64, description="Version of the consent text, "
                         "stored with each participant's consent.")
    text: str = Field(min_length=1, description="The consent text; a blank line ends a paragraph, "
                      "single line breaks are wrapping.")

    @property
    def paragraphs(self) -> list[str]:
        """The text as the consent page shows it: a blank line ends a paragraph and a single line break
        is the study file's wrapping (a TOML text wrapped at any width reads as running prose)."""
        blocks = re.split(r"\n[ \t]*\n", self.text.strip())
        return [" ".join(line.strip() for line in block.splitlines() if line.strip()) for block in blocks if block.strip()]


class ComprehensionQuestion(StrictModel):
    key: str = Field(pattern=KEY_PATTERN, description="Name of the question in the database.")
    question: str = Field(description="The question shown before the task.")
    options: tuple[str, ...] = Field(min_length=2, description="The answers offered.")
    answer: int = Field(ge=0, description="Index (0-based) of the right one among options.")

    @model_validator(mode="after")
    def _answer_in_range(self) -> ComprehensionQuestion:
        if self.answer >= len(self.options):
            raise ValueError(f"comprehension question {self.key!r}: answer {self.answer} is not an "
                             f"index of its {len(self.options)} options")
        return self


class Question(StrictModel):
    key: str = Field(pattern=KEY_PATTERN, description="Name of the question; the export's column "
                     "is q_KEY in participants.csv.")
    question: str = Field(description="The question of the end questionnaire.")
    required: bool = Field(True, description="Whether an empty answer is refused.")
    max_length: int = Field(2000, ge=1, le=20_000, description="Longest answer accepted, in "
                            "characters.")


class Completion(StrictModel):
    """The code shown at the end: a random code per participant (MTurk, direct), and the Prolific
    study's fixed completion code for the Prolific redirect (set it from Prolific's study page)."""

    prefix: str = Field("", max_length=16, description="Text before each participant's random "
                        "completion code.")
    length: int = Field(10, ge=6, le=32, description="Characters of the random part of the code.")
    prolific_code: str | None = Field(None, pattern=r"^[A-Za-z0-9_-]{1,64}$",
                                      description="Your Prolific study's completion code, for the "
                                      "redirect back to Prolific at the end.")
