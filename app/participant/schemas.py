"""Request and response bodies of the participant JSON API."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["AnswerIn", "AnswerOut", "StateOut", "StopIn", "StopOut", "TrialOut", "VideoUrls"]

_MS = Field(None, ge=0, le=1e10, description="browser performance.now() in milliseconds")


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StopIn(_In):
    video_time: float = Field(ge=0, le=3600, description="video currentTime (s) at the space press")
    client_ms: float | None = _MS


class AnswerIn(_In):
    idempotency_key: str = Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$",
                                 description="one random key per answer; resend it on every retry")
    choice: int = Field(ge=0, le=1000, description="the number drawn on the chosen agent")
    confidence: int = Field(ge=-1000, le=1000, description="the slider's value (study range)")
    video_time: float | None = Field(
        None, ge=0, le=3600, description="currentTime (s) at the space press; null if the video "
        "ended unstopped")
    loaded_ms: float | None = _MS
    play_ms: float | None = _MS
    space_ms: float | None = _MS
    click_ms: float | None = _MS
    submit_ms: float | None = _MS
    replays: int = Field(0, ge=0, le=1000)
    confidence_moved: bool | None = Field(
        None, description="whether the participant moved the confidence slider before submitting "
        "(null: not reported)")


class VideoUrls(BaseModel):
    webm: str | None = None
    mp4: str | None = None


class TrialOut(BaseModel):
    token: str
    position: int
    is_demo: bool
    number: int = Field(description="1-based number within the practice or the scored trials")
    of: int
    block: int = Field(0, description="0 for the practice, else the 1-based scored block (within "
                       "subjects one block per condition; the condition itself is not sent)")
    blocks: int = Field(1, description="scored blocks of the study (1 between subjects)")
    n_agents: int
    labels: list[int]
    video: VideoUrls
    poster: str
    seconds: float
    elapsed: float = Field(description="seconds of this trial's clock so far: since the video was "
                           "first issued (0 the first time); a reloaded page counts down from it")
    stopped: bool
    stop_video_time: float | None
    stop_points: int | None = Field(None, description="after a stop: the points a right answer "
                                    "scores (the server's clock included)")
    stop_clamped: bool = False
    resume: bool = Field(False, description="issued again mid-video (a reload): play from the "
                         "server's clock (``elapsed``), not from the start")
    grace_seconds: float = Field(0.0, description="how far the countdown may run ahead of the "
                                 "server's clock (the rule's grace; 0 after a reload)")
    mode: str = Field("watch", description="watch: play the video; probe: open the probe socket")
    probe: dict | None = Field(None, description="a probe trial: its socket's path and what the "
                               "canvas draws with (app.probe.look)")


class StopOut(BaseModel):
    token: str
    stopped: bool
    stop_video_time: float
    points_if_right: int = Field(description="the points a right answer to this trial scores")
    clamped: bool = Field(description="the server's clock, not the video's time, sets those points "
                          "(the page was reloaded, or the video started late)")


class StateOut(BaseModel):
    stage: str
    next_url: str
    answered: int
    total: int
    demos: int
    score: int
    max_score: int
    trial: TrialOut | None = None


class AnswerOut(BaseModel):
    token: str
    replayed: bool
    is_demo: bool
    choice: int
    leader: int
    correct: bool
    score: int
    clamped: bool = Field(False, description="the points were counted by the server's clock from "
                          "the video's first issue, not from the video's time")
    confidence: int
    total_score: int
    answered: int
    total: int
    review: VideoUrls
    replay: str | None = Field(None, description="a probe trial: the review replay's address")
    next_stage: str
    next_url: str
