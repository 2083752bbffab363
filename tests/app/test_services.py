"""Services called directly: assignment, resume, idempotency, scoring on store, withdrawal."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.errors import Conflict, Invalid, Msg, NotFound, StudyFull
from app.participant import journey as P
from app.participant import trials as T
from app.participant.assignment import condition_fill
from app.participant.entry import EntryParams
from app.participant.schemas import AnswerIn
from app.storage.db import Database
from app.storage.models import Answer, Participant, ParticipantStatus, Trial, utcnow
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from tests.app.arrivals import consent_at_once
from tests.app.study_env import write_study_file


@pytest.fixture
def setup(tmp_path: Path, db_url: str, fake_set: Path):  # noqa: ANN201
    def make(**overrides: object) -> tuple[Database, StudyContext]:
        definition = load_study_definition(write_study_file(tmp_path / "s.toml", fake_set, **overrides))
        db = Database(db_url, pool_size=10, max_overflow=10)
        with db.write() as s:
            study = StudyContext.from_row(sync_study(s, definition, load_stimulus_set(fake_set)))
        made.append(db)
        return db, study
    made: list[Database] = []
    yield make
    for db in made:
        db.dispose()


def new_participant(db: Database, study: StudyContext, consent: bool = True, when=None) -> int:  # noqa: ANN001
    now = when or utcnow()
    with db.write() as s:
        participant, _ = P.start_direct(s, study, now)
        if consent:
            P.give_consent(s, study, participant, "v1", now)
            P.check_comprehension(s, study, participant, {"stop": "0"}, now)
        return participant.id


def issue(db: Database, study: StudyContext, pid: int, when=None) -> T.TrialView:  # noqa: ANN001
    """The participant's current trial (issued at ``when`` if not yet shown), in a transaction."""
    with db.write() as s:
        return T.current_trial(s, study, s.get(Participant, pid), when or utcnow())


def answer_body(choice: int = 1, key: str = "key-00000001", **kw: object) -> AnswerIn:
    return AnswerIn(**{"idempotency_key": key, "choice": choice, "confidence": 60,
                       "video_time": 0.5, **kw})


def test_assignment_fills_least_filled_condition_first(setup) -> None:  # noqa: ANN001
    db, study = setup()
    ids = [new_participant(db, study) for _ in range(4)]
    with db.read() as s:
        conditions = [s.get(Participant, i).condition_id for i in ids]
        assert sorted(conditions.count(cid) for cid, _ in study.conditions) == [2, 2]
        assert conditions[0] != conditions[1]
        assert condition_fill(s, study, utcnow()) == {cid: 2 for cid, _ in study.conditions}


def test_inactive_participants_free_their_place(setup) -> None:  # noqa: ANN001
    db, study = setup()
    old = utcnow() - timedelta(hours=2)
    stale = new_participant(db, study, when=old)  # last seen 2 h ago, window is 30 min
    with db.read() as s:
        stale_condition = s.get(Participant, stale).condition_id
        assert condition_fill(s, study, utcnow())[stale_condition] == 0
    fresh = new_participant(db, study)
    with db.read() as s:
        # both conditions count 0 now; the stale one was ever assigned, so the other goes first
        assert s.get(Participant, fresh).condition_id != stale_condition


def test_full_study_refuses_new_participants(setup) -> None:  # noqa: ANN001
    db, study = setup()
    for _ in range(6):  # 3 per condition
        new_participant(db, study)
    with db.write() as s, pytest.raises(StudyFull):
        P.start_direct(s, study, utcnow())


def test_concurrent_arrivals_cannot_overfill(setup) -> None:  # noqa: ANN001
    db, study = setup()
    for _ in range(5):  # one place left
        new_participant(db, study)
    assert consent_at_once(db, study, 6) == ["assigned"] + ["full"] * 5
    with db.read() as s:
        assert sorted(condition_fill(s, study, utcnow()).values()) == [3, 3]


def test_trial_plan_demos_first_then_shuffled_scored(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    with db.read() as s:
        trials = s.scalars(select(Trial).where(Trial.participant_id == pid).order_by(Trial.position)).all()
        assert [t.is_demo for t in trials] == [True, False, False]
        assert {t.stimulus.condition_id for t in trials} == {s.get(Participant, pid).condition_id}
        assert len({t.token for t in trials}) == 3


def test_resume_gives_next_unanswered_trial_and_keeps_its_clock(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    t0 = utcnow()
    first = issue(db, study, pid, t0)
    token, issued = first.trial.token, first.trial.issued_at
    again = issue(db, study, pid, t0 + timedelta(seconds=30))  # a reload
    assert again.trial.token == token and again.trial.issued_at == issued
    assert again.trial.issue_count == 2
    with db.write() as s:
        T.submit_answer(s, study, s.get(Participant, pid), token, answer_body(), t0 + timedelta(seconds=31))
    nxt = issue(db, study, pid, t0 + timedelta(seconds=40))
    assert nxt.trial.token != token and nxt.trial.position == 1 and not nxt.trial.is_demo
    assert (nxt.number, nxt.of) == (1, 2)


def test_retry_with_same_key_is_not_counted_twice(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    now = utcnow()
    token = issue(db, study, pid, now).trial.token
    with db.write() as s:
        first = T.submit_answer(s, study, s.get(Participant, pid), token, answer_body(choice=2),
                                now + timedelta(seconds=2))
        assert not first.replayed
    with db.write() as s:
        again = T.submit_answer(s, study, s.get(Participant, pid), token, answer_body(choice=5),
                                now + timedelta(seconds=9))
        assert again.replayed and again.answer.choice_label == 2  # the stored answer, unchanged
    with db.write() as s, pytest.raises(Conflict, match="already answered"):
        T.submit_answer(s, study, s.get(Participant, pid), token,
                        answer_body(choice=5, key="another-key-1"), now + timedelta(seconds=9))
    with db.read() as s:
        assert s.scalar(select(func.count()).select_from(Answer)) == 1


def test_key_of_one_trial_cannot_answer_another(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    now = utcnow()
    with db.write() as s:
        token = T.current_trial(s, study, s.get(Participant, pid), now).trial.token
        T.submit_answer(s, study, s.get(Participant, pid), token, answer_body(), now)
    second = issue(db, study, pid, now).trial.token
    with db.write() as s, pytest.raises(Conflict, match=Msg.KEY_REUSED[:30]):
        T.submit_answer(s, study, s.get(Participant, pid), second, answer_body(), now)


def test_unissued_and_foreign_trials_are_refused(setup) -> None:  # noqa: ANN001
    db, study = setup()
    me, other = new_participant(db, study), new_participant(db, study)
    with db.read() as s:
        later = s.scalar(select(Trial.token).where(Trial.participant_id == me, Trial.position == 2))
        theirs = s.scalar(select(Trial.token).where(Trial.participant_id == other))
    with db.write() as s, pytest.raises(Conflict, match="not been shown"):
        T.submit_answer(s, study, s.get(Participant, me), later, answer_body(), utcnow())
    with db.write() as s, pytest.raises(NotFound):
        T.submit_answer(s, study, s.get(Participant, me), theirs, answer_body(), utcnow())


def test_answer_validation_against_the_study(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    token = issue(db, study, pid).trial.token
    with db.write() as s, pytest.raises(Invalid, match="choice 9 is not one of"):
        T.submit_answer(s, study, s.get(Participant, pid), token, answer_body(choice=9), utcnow())
    with db.write() as s, pytest.raises(Invalid, match="confidence must be between 0 and 100"):
        T.submit_answer(s, study, s.get(Participant, pid), token,
                        AnswerIn(idempotency_key="key-00000002", choice=1, confidence=101), utcnow())


def test_stored_answer_scored_by_server(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    t0 = utcnow()
    view = issue(db, study, pid, t0)
    token, leader = view.trial.token, view.stimulus.leader_label
    with db.write() as s:
        T.record_stop(s, study, s.get(Participant, pid), token, 1.2, 1234.0, t0 + timedelta(seconds=1.3))
        # A second stop (a retry) does not move the server's time of the press.
        T.record_stop(s, study, s.get(Participant, pid), token, 1.9, 1900.0, t0 + timedelta(seconds=5))
    with db.write() as s:
        body = answer_body(choice=leader, video_time=1.2, space_ms=1234.0, click_ms=2034.0)
        result = T.submit_answer(s, study, s.get(Participant, pid), token, body, t0 + timedelta(seconds=3))
        stored = result.answer
    # 2-s video, 100 points: 50 per whole second; stopped at 1.2 s -> 1 s on the counter -> 50
    assert stored.correct and stored.score == 50 and stored.leader_label == leader
    assert stored.server_stop_elapsed_ms == pytest.approx(1300)
    assert stored.server_elapsed_ms == pytest.approx(3000)
    assert stored.space_to_click_ms == pytest.approx(800)
    assert stored.is_demo and result.progress.score == 0  # demo points are not counted


def test_completion_needs_every_answer_then_gives_a_code(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    with db.write() as s, pytest.raises(Conflict):
        P.submit_questionnaire(s, study, s.get(Participant, pid), {"differences": "x"}, utcnow())
    for i in range(3):
        with db.write() as s:
            participant = s.get(Participant, pid)
            token = T.current_trial(s, study, participant, utcnow()).trial.token
            T.submit_answer(s, study, participant, token, answer_body(key=f"key-0000000{i}"), utcnow())
    with db.write() as s:
        participant = s.get(Participant, pid)
        assert P.stage(s, study, participant) == P.Stage.QUESTIONNAIRE
        with pytest.raises(Invalid, match="Please answer"):
            P.submit_questionnaire(s, study, participant, {"differences": "  "}, utcnow())
    with db.write() as s:
        code = P.submit_questionnaire(s, study, s.get(Participant, pid), {"differences": "<b>x</b>"}, utcnow())
    assert code.startswith("T-") and len(code) == 10
    with db.read() as s:
        participant = s.get(Participant, pid)
        assert participant.status == ParticipantStatus.COMPLETED
        assert participant.questionnaire == {"differences": "<b>x</b>"}


def test_withdrawal_deletes_answers(setup) -> None:  # noqa: ANN001
    db, study = setup()
    pid = new_participant(db, study)
    keep = new_participant(db, study)
    for who in (pid, keep):
        with db.write() as s:
            participant = s.get(Participant, who)
            token = T.current_trial(s, study, participant, utcnow()).trial.token
            T.submit_answer(s, study, participant, token, answer_body(), utcnow())
    with db.write() as s:
        assert P.withdraw(s, study, s.get(Participant, pid), utcnow()) == 1
    with db.read() as s:
        assert s.scalar(select(func.count()).select_from(Answer).where(Answer.participant_id == pid)) == 0
        assert s.scalar(select(func.count()).select_from(Trial).where(Trial.participant_id == pid)) == 0
        assert s.scalar(select(func.count()).select_from(Answer).where(Answer.participant_id == keep)) == 1
        assert s.get(Participant, pid).status == ParticipantStatus.WITHDRAWN


def test_repeat_worker_is_refused_and_unfinished_one_resumes(setup) -> None:  # noqa: ANN001
    db, study = setup()
    params = EntryParams(platform="mturk", mode="sandbox", worker_id="W1", assignment_id="A1",
                         hit_id="H1", turk_submit_to="https://workersandbox.mturk.com")
    with db.write() as s:
        entry = P.enter(s, study, params, None, utcnow())
        assert entry.kind == "participant" and entry.session_token
        pid = entry.participant.id
    with db.write() as s:  # another browser, same worker, same assignment: resumes, new cookie
        again = P.enter(s, study, params, None, utcnow())
        assert again.kind == "participant" and again.participant.id == pid and again.session_token
        token = again.session_token
    with db.write() as s:  # another browser with a new assignment (issue 19): refused, untouched
        other = P.enter(s, study, EntryParams(**{**params.__dict__, "assignment_id": "A2"}), None, utcnow())
        assert other.kind == "other_attempt" and other.session_token is None
    with db.write() as s:  # the browser that holds the session moves it to a new assignment
        moved = P.enter(s, study, EntryParams(**{**params.__dict__, "assignment_id": "A2"}), token, utcnow())
        assert moved.kind == "participant" and moved.session_token is None
        assert moved.participant.identity.assignment_id == "A2"
    with db.write() as s:
        s.get(Participant, pid).status = ParticipantStatus.COMPLETED
    with db.write() as s:
        assert P.enter(s, study, params, None, utcnow()).kind == "refused"


def test_preview_stores_nothing(setup) -> None:  # noqa: ANN001
    db, study = setup()
    with db.write() as s:
        assert P.enter(s, study, EntryParams(platform="mturk", mode="preview", preview=True),
                       None, utcnow()).kind == "preview"
    with db.read() as s:
        assert s.scalar(select(func.count()).select_from(Participant)) == 0
