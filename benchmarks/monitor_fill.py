"""Completed participants written straight into a study's database (bulk inserts), for
benchmarks/bench_monitor.py: the rows the site would have stored for people who took the whole
study, each condition in turn, with varied choices, confidences and stop times."""

from __future__ import annotations

import random
from datetime import timedelta

from sqlalchemy import insert, select

from app.security import hash_token, new_public_id, new_token
from app.storage.db import Database
from app.storage.models import Answer, Condition, Participant, Stimulus, Study, Trial, utcnow

__all__ = ["fill_completed"]

BATCH = 100  # participants per transaction


def _plan(db: Database, slug: str) -> tuple[int, dict[int, list[Stimulus]]]:
    with db.read() as session:
        study_id = session.scalar(select(Study.id).where(Study.slug == slug))
        if study_id is None:
            raise ValueError(f"no study {slug!r} in the database (start the server first)")
        conditions = session.scalars(select(Condition.id).where(Condition.study_id == study_id)
                                     .order_by(Condition.position)).all()
        stimuli = {cid: list(session.scalars(select(Stimulus).where(Stimulus.condition_id == cid)
                                             .order_by(Stimulus.role, Stimulus.index)))
                   for cid in conditions}
    # Demos first, then the scored videos (role "demo" sorts before "trial").
    return study_id, stimuli


def fill_completed(db: Database, slug: str, n: int, seed: int) -> int:
    """Add ``n`` completed participants (spread over the conditions); returns the answers added."""
    study_id, stimuli = _plan(db, slug)
    conditions = list(stimuli)
    rng = random.Random(seed)
    now = utcnow()
    answers = 0
    for first in range(0, n, BATCH):
        people, plans = [], []
        for i in range(first, min(n, first + BATCH)):
            cid = conditions[i % len(conditions)]
            start = now - timedelta(minutes=rng.uniform(30, 2000))
            people.append(dict(
                public_id=new_public_id(), study_id=study_id, condition_id=cid, platform="direct",
                mode="direct", status="completed", session_token_hash=hash_token(new_token()),
                created_at=start, last_seen_at=start + timedelta(minutes=25), consented_at=start,
                consent_version="v1", assigned_at=start, comprehension_passed_at=start,
                trials_finished_at=start + timedelta(minutes=24),
                completed_at=start + timedelta(minutes=25), completion_code=new_token(),
                questionnaire={"differences": "the leader moved first"}))
            plans.append((cid, start))
        with db.write() as session:
            ids = session.scalars(insert(Participant).returning(Participant.id, sort_by_parameter_order=True), people).all()
            trials, answered = [], []
            for pid, (cid, start) in zip(ids, plans, strict=True):
                for position, s in enumerate(stimuli[cid]):
                    stop = rng.uniform(0.2, 1.9)
                    trials.append(dict(
                        token=new_token(), participant_id=pid, stimulus_id=s.id, position=position,
                        is_demo=s.role == "demo", block=0 if s.role == "demo" else 1,
                        issued_at=start, issue_count=1,
                        stopped_at=start + timedelta(seconds=stop + 0.3), stop_video_time=stop))
                    choice = rng.choice(s.labels)
                    correct = choice == s.leader_label
                    left = 2.0 - stop
                    answered.append(dict(
                        participant_id=pid, idempotency_key=new_token(), is_demo=s.role == "demo",
                        choice_label=choice, leader_label=s.leader_label, correct=correct,
                        confidence=rng.randint(0, 100), score=50 * int(left + 0.999) if correct else 0,
                        received_at=start + timedelta(seconds=stop + 2), server_elapsed_ms=2300.0,
                        server_stop_elapsed_ms=(stop + 0.3) * 1000, reported_video_time=stop,
                        reported_time_left=left, time_left_used=left,
                        space_to_click_ms=rng.uniform(300, 2000), replays=0))
            trial_ids = session.scalars(insert(Trial).returning(Trial.id, sort_by_parameter_order=True), trials).all()
            for row, tid in zip(answered, trial_ids, strict=True):
                row["trial_id"] = tid
            session.execute(insert(Answer), answered)
            answers += len(answered)
    return answers
