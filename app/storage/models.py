"""Database tables of the study site (SQLAlchemy 2.0 typed models).

Research data (participants, trials, answers) carries only the pseudonymous ``public_id``; the
platform identities (MTurk workerId / assignmentId, Prolific PID / session) live apart in
``worker_identities`` so exports never need to touch them. Every time stored is the server's clock in
UTC; the browser's own clock readings (``performance.now()`` milliseconds) sit beside them.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    func,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = [
    "Answer",
    "Base",
    "BonusBatch",
    "BonusPayment",
    "Condition",
    "Participant",
    "ParticipantStatus",
    "ResearcherSession",
    "Stimulus",
    "Study",
    "Trial",
    "WorkerIdentity",
    "utcnow",
]


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes on every backend (SQLite keeps no zone, so it is restored)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given to a UTC column")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class ParticipantStatus:
    """Values of ``participants.status`` ("abandoned" is derived from ``last_seen_at``, not stored)."""

    STARTED = "started"          # entered the study, has not consented yet
    IN_PROGRESS = "in_progress"  # consented and assigned a condition
    COMPLETED = "completed"      # answered every trial and the questionnaire
    WITHDRAWN = "withdrawn"      # withdrew; answers deleted
    ALL = (STARTED, IN_PROGRESS, COMPLETED, WITHDRAWN)


class Base(DeclarativeBase):
    type_annotation_map = {datetime: UTCDateTime(), dict[str, Any]: JSON, list[Any]: JSON}


class Study(Base):
    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(primary_key=True)
    slug: Mapped[str] = mapped_column(String(64), unique=True)
    title: Mapped[str] = mapped_column(String(200))
    definition: Mapped[dict[str, Any]] = mapped_column(JSON)
    manifest_path: Mapped[str] = mapped_column(Text)
    is_open: Mapped[bool] = mapped_column(Boolean, default=True)
    # The study's draft/published study on Prolific (``leaderid prolific create``), and what the
    # platforms last said about recruitment (``app.researcher.recruitment``): places and counts.
    prolific_study_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    recruitment: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, server_default=func.now())
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow,
                                                 server_default=func.now())

    conditions: Mapped[list[Condition]] = relationship(
        back_populates="study", order_by="Condition.position")


class Condition(Base):
    """One condition: what its participants see (between subjects), or one of the blocks every
    participant sees (within subjects). ``algorithm`` holds the condition's name: its algorithm's
    name, or with the study's ``[factors]`` the algorithm and the factors' levels (e.g.
    ``ours/high-clutter``; what each shows is in the study's snapshot, ``app.study.store``)."""

    __tablename__ = "conditions"
    __table_args__ = (UniqueConstraint("study_id", "algorithm"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    algorithm: Mapped[str] = mapped_column(String(64))
    position: Mapped[int] = mapped_column(Integer)

    study: Mapped[Study] = relationship(back_populates="conditions")


class Stimulus(Base):
    """One video pair of the stimulus set (manifest entry); ``leader_label`` never leaves the server
    before the answer is stored."""

    __tablename__ = "stimuli"
    __table_args__ = (
        UniqueConstraint("study_id", "stimulus_key"),
        UniqueConstraint("study_id", "question_token"),
        UniqueConstraint("study_id", "review_token"),
        UniqueConstraint("study_id", "poster_token"),
        Index("ix_stimuli_condition_role", "condition_id", "role", "index"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    condition_id: Mapped[int] = mapped_column(ForeignKey("conditions.id", ondelete="CASCADE"))
    stimulus_key: Mapped[str] = mapped_column(String(64))
    role: Mapped[str] = mapped_column(String(8))  # "demo" | "trial"
    index: Mapped[int] = mapped_column(Integer)
    leader_label: Mapped[int] = mapped_column(Integer)
    labels: Mapped[list[Any]] = mapped_column(JSON)
    n_agents: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int | None] = mapped_column(BigInteger, nullable=True)  # episode seeds are uint32
    success: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    question_token: Mapped[str] = mapped_column(String(64))
    review_token: Mapped[str] = mapped_column(String(64))
    poster_token: Mapped[str] = mapped_column(String(64))
    formats: Mapped[list[Any]] = mapped_column(JSON)

    condition: Mapped[Condition] = relationship()


class Participant(Base):
    __tablename__ = "participants"
    __table_args__ = (
        UniqueConstraint("study_id", "completion_code"),
        Index("ix_participants_study_condition_status", "study_id", "condition_id", "status"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    public_id: Mapped[str] = mapped_column(String(32), unique=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    condition_id: Mapped[int | None] = mapped_column(
        ForeignKey("conditions.id", ondelete="SET NULL"), nullable=True)
    platform: Mapped[str] = mapped_column(String(16))  # "mturk" | "prolific" | "direct"
    mode: Mapped[str] = mapped_column(String(16))      # "live" | "sandbox" | "direct"
    status: Mapped[str] = mapped_column(String(16), default=ParticipantStatus.STARTED)
    session_token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, server_default=func.now())
    last_seen_at: Mapped[datetime] = mapped_column(default=utcnow, server_default=func.now())
    consented_at: Mapped[datetime | None] = mapped_column(nullable=True)
    consent_version: Mapped[str | None] = mapped_column(String(64), nullable=True)
    assigned_at: Mapped[datetime | None] = mapped_column(nullable=True)
    comprehension_attempts: Mapped[int] = mapped_column(Integer, default=0)
    comprehension_passed_at: Mapped[datetime | None] = mapped_column(nullable=True)
    trials_finished_at: Mapped[datetime | None] = mapped_column(nullable=True)
    completed_at: Mapped[datetime | None] = mapped_column(nullable=True)
    withdrawn_at: Mapped[datetime | None] = mapped_column(nullable=True)
    completion_code: Mapped[str | None] = mapped_column(String(64), nullable=True)
    questionnaire: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    # Within subjects: the row of the study's counterbalancing square whose condition order the
    # participant's blocks follow (``condition_id`` stays empty); None between subjects.
    order_row: Mapped[int | None] = mapped_column(Integer, nullable=True)

    condition: Mapped[Condition | None] = relationship()
    identity: Mapped[WorkerIdentity | None] = relationship(
        back_populates="participant", uselist=False, cascade="all, delete-orphan")


class WorkerIdentity(Base):
    """Who the participant is on the recruiting platform; kept apart from the research tables."""

    __tablename__ = "worker_identities"
    __table_args__ = (UniqueConstraint("study_id", "platform", "worker_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), unique=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    platform: Mapped[str] = mapped_column(String(16))
    worker_id: Mapped[str] = mapped_column(String(128))
    assignment_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    hit_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    turk_submit_to: Mapped[str | None] = mapped_column(String(512), nullable=True)
    prolific_study_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    prolific_session_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow, server_default=func.now())
    # The submission's (Prolific) or assignment's (MTurk) status as last fetched from the platform.
    platform_status: Mapped[str | None] = mapped_column(String(32), nullable=True)
    platform_checked_at: Mapped[datetime | None] = mapped_column(nullable=True)

    participant: Mapped[Participant] = relationship(back_populates="identity")


class BonusBatch(Base):
    """One bonus batch of a study on a platform: written before any money moves and after.

    ``state``: ``created`` (recorded; on Prolific, ``external_id`` is the bulk bonus payment once
    Prolific made it), ``paying`` (the pay request was sent; its outcome is checked before
    anything else happens, never sent again), ``paid``. A batch belongs to a round (``label``);
    a participant gets at most one bonus per round (``BonusPayment``'s unique key), so a rerun,
    or a run after a crash, finishes the recorded batch instead of paying anyone again."""

    __tablename__ = "bonus_batches"

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    platform: Mapped[str] = mapped_column(String(16))     # "prolific" | "mturk"
    label: Mapped[str] = mapped_column(String(64))
    state: Mapped[str] = mapped_column(String(16))        # "created" | "paying" | "paid"
    external_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    total_cents: Mapped[int] = mapped_column(Integer)     # the bonuses, without platform fees
    charged_cents: Mapped[int | None] = mapped_column(Integer, nullable=True)  # as the platform said
    created_at: Mapped[datetime] = mapped_column(default=utcnow, server_default=func.now())
    pay_requested_at: Mapped[datetime | None] = mapped_column(nullable=True)
    paid_at: Mapped[datetime | None] = mapped_column(nullable=True)

    payments: Mapped[list[BonusPayment]] = relationship(back_populates="batch", order_by="BonusPayment.id")


class BonusPayment(Base):
    """One participant's bonus in a batch; ``recipient`` is the platform's id it is paid to (the
    Prolific submission = SESSION_ID, the MTurk assignment)."""

    __tablename__ = "bonus_payments"
    __table_args__ = (UniqueConstraint("study_id", "platform", "label", "recipient"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    batch_id: Mapped[int] = mapped_column(ForeignKey("bonus_batches.id", ondelete="CASCADE"), index=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    platform: Mapped[str] = mapped_column(String(16))
    label: Mapped[str] = mapped_column(String(64))
    participant_id: Mapped[int | None] = mapped_column(
        ForeignKey("participants.id", ondelete="SET NULL"), nullable=True)
    recipient: Mapped[str] = mapped_column(String(128))
    amount_cents: Mapped[int] = mapped_column(Integer)
    score: Mapped[int | None] = mapped_column(Integer, nullable=True)  # the paid score it came from
    paid_at: Mapped[datetime | None] = mapped_column(nullable=True)

    batch: Mapped[BonusBatch] = relationship(back_populates="payments")


class Trial(Base):
    """One planned video of a participant, in the order they see it; created at assignment."""

    __tablename__ = "trials"
    __table_args__ = (UniqueConstraint("participant_id", "position"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    token: Mapped[str] = mapped_column(String(32), unique=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id", ondelete="CASCADE"))
    stimulus_id: Mapped[int] = mapped_column(ForeignKey("stimuli.id", ondelete="CASCADE"))
    position: Mapped[int] = mapped_column(Integer)
    is_demo: Mapped[bool] = mapped_column(Boolean)
    # 0: the practice videos; 1..k: the scored block (between subjects every scored video is in 1).
    block: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    issued_at: Mapped[datetime | None] = mapped_column(nullable=True)
    # First issued again before its stop (a reload mid-video): from then on the stop is scored by
    # the server's clock alone (app.participant.trials.grace_for).
    reissued_at: Mapped[datetime | None] = mapped_column(nullable=True)
    issue_count: Mapped[int] = mapped_column(Integer, default=0)
    stopped_at: Mapped[datetime | None] = mapped_column(nullable=True)
    stop_video_time: Mapped[float | None] = mapped_column(Float, nullable=True)
    stop_client_ms: Mapped[float | None] = mapped_column(Float, nullable=True)

    stimulus: Mapped[Stimulus] = relationship()
    answer: Mapped[Answer | None] = relationship(back_populates="trial", uselist=False)


class Answer(Base):
    """A stored answer; one per trial. ``idempotency_key`` recognises a retried submission."""

    __tablename__ = "answers"
    __table_args__ = (UniqueConstraint("participant_id", "idempotency_key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), unique=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id", ondelete="CASCADE"),
                                                index=True)
    idempotency_key: Mapped[str] = mapped_column(String(64))
    is_demo: Mapped[bool] = mapped_column(Boolean)
    choice_label: Mapped[int] = mapped_column(Integer)
    leader_label: Mapped[int] = mapped_column(Integer)
    correct: Mapped[bool] = mapped_column(Boolean)
    confidence: Mapped[int] = mapped_column(Integer)
    score: Mapped[int] = mapped_column(Integer)
    received_at: Mapped[datetime] = mapped_column(default=utcnow, server_default=func.now())
    # Server's own measurement: trial issued -> space press received, issued -> answer received.
    server_stop_elapsed_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    server_elapsed_ms: Mapped[float] = mapped_column(Float)
    # What the browser reported, and what the score was computed from.
    reported_video_time: Mapped[float | None] = mapped_column(Float, nullable=True)
    reported_time_left: Mapped[float] = mapped_column(Float)
    time_left_used: Mapped[float] = mapped_column(Float)
    clamped: Mapped[bool] = mapped_column(Boolean, default=False)
    too_fast: Mapped[bool] = mapped_column(Boolean, default=False)
    client_loaded_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    client_play_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    client_space_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    client_click_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    client_submit_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    space_to_click_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    replays: Mapped[int] = mapped_column(Integer, default=0)
    # Whether the confidence slider was moved before submitting (None: the page did not say).
    confidence_moved: Mapped[bool | None] = mapped_column(Boolean, nullable=True)

    trial: Mapped[Trial] = relationship(back_populates="answer")


class ResearcherSession(Base):
    """A signed-in researcher browser. The cookie holds a random token; the row keeps its SHA-256,
    the fingerprint of the researcher token it was signed in with (a changed token invalidates every
    session made with the old one) and when it expires. Signing out deletes the row."""

    __tablename__ = "researcher_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    token_fingerprint: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow, server_default=func.now())
    expires_at: Mapped[datetime] = mapped_column(index=True)
