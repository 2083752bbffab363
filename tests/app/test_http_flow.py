"""Whole participant sessions over HTTP (TestClient) on SQLite and PostgreSQL."""

from __future__ import annotations

from urllib.parse import parse_qs, urlsplit

from sqlalchemy import func, select

from app.storage.models import (
    Answer,
    Participant,
    ParticipantStatus,
    Stimulus,
    Trial,
    WorkerIdentity,
)
from tests.app.flow import Person, media_file
from tests.app.study_env import Env


def location_path(response) -> str:  # noqa: ANN001
    return urlsplit(response.headers["location"]).path


def count(env: Env, model) -> int:  # noqa: ANN001
    with env.db.read() as s:
        return s.scalar(select(func.count()).select_from(model))


def test_direct_link_session_end_to_end(env: Env) -> None:
    person = Person(env.client.app)
    assert person.get().status_code == 200  # the welcome page stores nothing
    assert count(env, Participant) == 0
    person.begin()
    results = person.play_all(choice=1)
    assert [r["is_demo"] for r in results] == [True, False, False]
    assert results[-1]["next_stage"] == "questionnaire"
    done = person.questionnaire("It moved <script>alert(1)</script> first.")
    assert done.status_code == 303 and done.headers["location"].endswith("/done")
    page = person.follow("/done")
    code = page.text.split('id="completion-code">')[1].split("<")[0]
    assert code.startswith("T-")
    with env.db.read() as s:
        participant = s.scalars(select(Participant)).one()
        assert participant.status == ParticipantStatus.COMPLETED
        assert participant.completion_code == code and participant.consent_version == "v1"
        assert participant.consented_at is not None and participant.comprehension_attempts == 1
        answers = s.scalars(select(Answer).order_by(Answer.id)).all()
        assert len(answers) == 3
        for answer, shown in zip(answers, results, strict=True):
            assert answer.leader_label == shown["leader"] and answer.choice_label == 1
            assert answer.correct == (answer.leader_label == 1)
            assert answer.score == (100 if answer.correct else 0)  # 2-s video stopped at 0.5 s
            assert answer.server_stop_elapsed_ms is not None and answer.received_at is not None
            assert answer.reported_video_time == 0.5 and answer.space_to_click_ms == 750.0
        assert sum(r["score"] for r in results if not r["is_demo"]) == results[-1]["total_score"]
        assert participant.questionnaire["differences"].startswith("It moved <script>")
    assert "<script>alert(1)" not in page.text


def test_mturk_preview_stores_nothing_and_accepted_hit_submits_to_turk(env: Env) -> None:
    person = Person(env.client.app)
    preview = person.get("", assignmentId="ASSIGNMENT_ID_NOT_AVAILABLE", hitId="HIT1")
    assert preview.status_code == 200 and "Accept the HIT" in preview.text
    assert "set-cookie" not in preview.headers and count(env, Participant) == 0
    entry = person.enter_mturk(worker="WORKER1", assignment="ASSIGN1")
    assert entry.status_code == 303 and location_path(entry).endswith("/consent")
    assert person.consent().status_code == 303
    assert person.pass_check().status_code == 303
    person.page_csrf("/task")
    person.play_all()
    person.questionnaire()
    page = person.follow("/done").text
    assert 'action="https://workersandbox.mturk.com/mturk/externalSubmit"' in page
    assert 'name="assignmentId" value="ASSIGN1"' in page
    with env.db.read() as s:
        identity = s.scalars(select(WorkerIdentity)).one()
        assert (identity.worker_id, identity.assignment_id, identity.hit_id) == ("WORKER1", "ASSIGN1", "HIT1")
        assert s.scalars(select(Participant)).one().mode == "sandbox"
    # The same worker again (a new HIT of this study): turned away with a clear page.
    again = Person(env.client.app).enter_mturk(worker="WORKER1")
    assert again.status_code == 403 and "already taken part" in again.text


def test_prolific_session_redirects_with_study_code(env: Env) -> None:
    person = Person(env.client.app)
    entry = person.get("", PROLIFIC_PID="5f0c1d2e3a4b5c6d7e8f9a0b", STUDY_ID="S1", SESSION_ID="X1")
    assert entry.status_code == 303
    person.consent()
    person.pass_check()
    person.page_csrf("/task")
    person.play_all()
    person.questionnaire()
    page = person.follow("/done").text
    assert 'href="https://app.prolific.com/submissions/complete?cc=PROCODE1"' in page


def test_reload_resumes_at_next_unanswered_trial(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    first = person.trial().json()["trial"]
    person.stop(first["token"])
    person.answer(first["token"], 1)
    second = person.trial().json()["trial"]
    assert person.stop(second["token"], 0.8).status_code == 200
    # Reload: the link, every page and the API bring the participant back to the same trial.
    assert person.get().headers["location"].endswith("/task")
    assert person.get("/consent").headers["location"].endswith("/task")
    again = person.trial().json()["trial"]
    assert again["token"] == second["token"] and again["stopped"] and again["stop_video_time"] == 0.8
    assert (again["number"], again["of"], again["is_demo"]) == (1, 2, False)


def test_mturk_worker_returning_in_new_browser_resumes(env: Env) -> None:
    first = Person(env.client.app)
    first.enter_mturk(worker="W42", assignment="A1")
    first.consent()
    first.pass_check()
    first.page_csrf("/task")
    token = first.trial().json()["trial"]["token"]
    first.answer(token, 2)
    other = Person(env.client.app)
    assert location_path(other.enter_mturk(worker="W42", assignment="A1")).endswith("/task")
    other.page_csrf("/task")
    state = other.trial().json()
    assert state["answered"] == 1 and state["trial"]["position"] == 1


def test_withdrawal_deletes_answers_and_says_so(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    trial = person.trial().json()["trial"]
    person.answer(trial["token"], 1)
    assert count(env, Answer) == 1
    csrf = person.page_csrf("/withdraw")
    response = person.post_form("/withdraw", {"csrf_token": csrf})
    assert response.headers["location"].endswith("/withdrawn")
    assert "answers have been deleted" in person.follow("/withdrawn").text
    assert count(env, Answer) == 0 and count(env, Trial) == 0
    assert person.trial().status_code == 410
    assert person.get("/task").headers["location"].endswith("/withdrawn")


def test_wrong_comprehension_answer_keeps_participant_on_instructions(env: Env) -> None:
    person = Person(env.client.app)
    person.start_direct()
    person.consent()
    response = person.pass_check(answer="1")
    assert response.status_code == 422 and "not right" in response.text
    assert person.get("/task").headers["location"].endswith("/instructions")
    assert person.pass_check(answer="0").headers["location"].endswith("/task")
    with env.db.read() as s:
        assert s.scalars(select(Participant)).one().comprehension_attempts == 2


def test_consent_page_shows_the_text_in_paragraphs_escaped(env: Env) -> None:
    person = Person(env.client.app)
    person.start_direct()
    page = person.get("/consent")
    assert page.status_code == 200
    assert '<div class="consent-text">\n    <p>Test consent &lt;b&gt;text&lt;/b&gt;.</p>\n  </div>' in page.text


def test_declining_consent_keeps_nothing(env: Env) -> None:
    person = Person(env.client.app)
    person.start_direct()
    csrf = person.page_csrf("/consent")
    response = person.post_form("/consent", {"csrf_token": csrf, "consent_version": "v1",
                                             "decision": "decline"})
    assert response.status_code == 200 and "Nothing about you has been stored" in response.text
    assert count(env, Participant) == 0


def test_balanced_assignment_over_http(env: Env) -> None:
    people = [Person(env.client.app) for _ in range(4)]
    for person in people:
        person.begin()
    with env.db.read() as s:
        per_condition = s.execute(select(Participant.condition_id, func.count())
                                  .group_by(Participant.condition_id)).all()
    assert sorted(n for _, n in per_condition) == [2, 2]


def test_trial_api_never_carries_the_leader_before_the_answer(env: Env) -> None:
    person = Person(env.client.app)
    person.begin()
    state = person.trial()
    trial = state.json()["trial"]
    with env.db.read() as s:
        stimulus = s.scalar(select(Stimulus).join(Trial, Trial.stimulus_id == Stimulus.id)
                            .where(Trial.token == trial["token"]))
    assert "leader" not in state.text
    assert stimulus.review_token not in state.text and stimulus.stimulus_key not in state.text
    task_page = person.follow("/task").text
    assert stimulus.review_token not in task_page and "leader_label" not in task_page
    stop = person.stop(trial["token"])
    assert "leader" not in stop.text
    answered = person.answer(trial["token"], 1).json()
    assert answered["leader"] == stimulus.leader_label
    # The review URL names the participant's own alias of the review file, which the server maps.
    assert stimulus.review_token not in answered["review"]["webm"]
    assert media_file(answered["review"]["webm"]) == f"{stimulus.review_token}.webm"


def test_browser_that_refuses_the_cookie_is_told_and_can_reopen_in_a_new_tab(env: Env) -> None:
    """Inside MTurk's cross-site frame a browser may drop the session cookie (older Safari, or all
    cookies blocked): the next page says so and links to a new tab that resumes the same session."""
    framed = Person(env.client.app)
    entry = framed.enter_mturk(worker="W77", assignment="A77")
    url = urlsplit(entry.headers["location"])
    query = parse_qs(url.query)
    assert query["new"] == ["1"] and query["workerId"] == ["W77"] and query["assignmentId"] == ["A77"]
    framed.client.cookies.clear()  # what a cookie-refusing browser sends next: no cookie
    blocked = framed.client.get(f"{url.path}?{url.query}", follow_redirects=False)
    assert blocked.status_code == 403 and "did not keep this study" in blocked.text
    reopen = blocked.text.split('class="button" href="')[1].split('"')[0].replace("&amp;", "&")
    assert urlsplit(reopen).path == "/study/test-study"
    assert parse_qs(urlsplit(reopen).query)["workerId"] == ["W77"] and "new" not in reopen
    # The new tab is a first-party context: the cookie sticks, and the session is the same one.
    tab = Person(env.client.app)
    resumed = tab.client.get(reopen, follow_redirects=True)
    assert resumed.status_code == 200 and "consent" in str(resumed.url)
    assert tab.consent().status_code == 303
    assert count(env, Participant) == 1 and count(env, WorkerIdentity) == 1
    # A browser that keeps the cookie never sees the page, mark or not.
    ok = Person(env.client.app)
    ok.start_direct()
    page = ok.get("/consent", new="1")
    assert page.status_code == 200 and "did not keep" not in page.text
