"""The browser side of losing nothing: while the server cannot store answers (503), the page keeps
the answer (also across a reload), says it is retrying, and sends it again with the same key until
the server confirms; the completion code exists only once the server holds every expected answer."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from app.storage.models import Answer, Participant, ParticipantStatus
from tests.app.chromium import enter_direct, finish, play_and_answer
from tests.app.flow import Person
from tests.app.study_env import Env


def test_completion_code_only_once_every_answer_is_held(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    assert person.answer(token, 1).status_code == 200
    # One answer short: the questionnaire, the end page and its code stay closed.
    early = person.post_form("/questionnaire", {"csrf_token": person.csrf, "a_differences": "x"})
    assert early.status_code == 303 and early.headers["location"].endswith("/task")
    assert person.get("/done").headers["location"].endswith("/task")
    with sqlite_env.db.read() as s:
        assert s.scalar(select(Participant.completion_code)) is None
    person.play_all()
    assert person.questionnaire().status_code == 303
    assert 'id="completion-code"' in person.follow("/done").text
    with sqlite_env.db.read() as s:
        assert len(s.scalars(select(Answer)).all()) == sqlite_env.study.total_trials


@pytest.mark.browser
@pytest.mark.slow
def test_page_keeps_an_answer_through_an_outage_and_a_reload(live, page) -> None:  # noqa: ANN001
    env, base = live
    down = {"on": False, "refused": 0}
    sent: list[dict] = []

    def answers(route, request) -> None:  # noqa: ANN001
        sent.append(request.post_data_json)
        if down["on"]:
            down["refused"] += 1
            route.fulfill(status=503, content_type="application/json", headers={"Retry-After": "5"},
                          body='{"detail": "The study\'s database is not reachable for the moment"}')
            return
        route.continue_()

    page.route("**/api/trials/*/answer", answers)
    enter_direct(page, base)
    play_and_answer(page, "space", 1, 0)                  # the demo, stored
    page.click("#next")
    page.wait_for_function("() => document.getElementById('trial-label').textContent.startsWith('Video 1')")
    down["on"] = True
    page.wait_for_selector("#stop:not([disabled])")
    page.keyboard.press("Space")
    page.click("#choices button[data-label='3']")
    page.click("#submit")
    page.wait_for_selector("#saving:not(.hidden)")
    page.wait_for_function("() => document.getElementById('saving').textContent.includes('retrying')")
    page.wait_for_timeout(1200)
    assert down["refused"] >= 2
    page.reload()                                           # the participant reloads, still down
    page.wait_for_timeout(1500)
    with env.db.read() as s:
        assert len(s.scalars(select(Answer)).all()) == 1
    assert "completion-code" not in page.content()
    down["on"] = False                                      # the database is back
    page.wait_for_function("() => document.getElementById('trial-label').textContent.startsWith('Video 2')",
                           timeout=20_000)
    play_and_answer(page, "space", 4, 0)
    page.click("#next")
    code = finish(page, "It waited for the server.")
    with env.db.read() as s:
        stored = s.scalars(select(Answer).order_by(Answer.id)).all()
        participant = s.scalars(select(Participant)).one()
    assert participant.status == ParticipantStatus.COMPLETED and participant.completion_code == code
    assert [a.choice_label for a in stored] == [1, 3, 4]
    outage_keys = {b["idempotency_key"] for b in sent if b["choice"] == 3}
    assert outage_keys == {stored[1].idempotency_key}     # one key, before and after the reload
    assert len([b for b in sent if b["choice"] == 3]) >= down["refused"] + 1
