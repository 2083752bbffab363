"""A real participant in Chromium (Playwright): MTurk entry → consent → instructions check → a demo
and two scored trials (space bar, the Stop button, and a video left to run out) → questionnaire →
completion code; then the database is checked."""

from __future__ import annotations

import re

import pytest
from sqlalchemy import select

from app.storage.models import Answer, Participant, ParticipantStatus, Trial, WorkerIdentity
from tests.app.chromium import (
    current_leader,
    enter_direct,
    finish,
    launch,
    play_and_answer,
    playwright_api,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_participant_in_a_real_browser(live, page) -> None:  # noqa: ANN001
    env, base = live
    submit_to = "https://workersandbox.mturk.com"
    page.goto(f"{base}/study/test-study?assignmentId=ASSIGNB1&hitId=HITB1&workerId=WORKERB1"
              f"&turkSubmitTo={submit_to}")
    page.wait_for_selector("#agree")
    assert "Test consent <b>text</b>." in page.locator(".consent-text").inner_text()
    page.click("#agree")
    page.wait_for_selector("#check")
    # The picture (a practice frame, made at the first request here; `leaderid serve` makes it
    # before serving) loads.
    page.wait_for_function("() => { const img = document.querySelector('.instructions img');"
                           " return img.complete && img.naturalWidth > 0; }")
    page.check("input[name=q_stop][value='0']")
    page.click("#check-submit")

    page.wait_for_selector("#task")
    page.wait_for_selector("#trial-label:has-text('Practice 1 of 1')")  # set after the page fetches its trial
    feedback = [play_and_answer(page, "space", 1, 10)]
    page.click("#next")
    page.wait_for_function("() => document.getElementById('trial-label').textContent.startsWith('Video 1 of 2')")
    leader = current_leader(env)
    feedback.append(play_and_answer(page, "button", leader, 0))
    page.click("#next")
    page.wait_for_function("() => document.getElementById('trial-label').textContent.startsWith('Video 2 of 2')")
    feedback.append(play_and_answer(page, "wait", 6, 3))
    page.click("#next")

    code = finish(page, "The leader moved first; the others followed it.")
    form = page.locator("#mturk-submit")
    assert form.get_attribute("action") == f"{submit_to}/mturk/externalSubmit"
    assert page.locator("#mturk-submit input[name=assignmentId]").get_attribute("value") == "ASSIGNB1"

    with env.db.read() as s:
        participant = s.scalars(select(Participant)).one()
        assert participant.status == ParticipantStatus.COMPLETED
        assert participant.completion_code == code
        assert participant.questionnaire["differences"].startswith("The leader moved first")
        assert s.scalars(select(WorkerIdentity)).one().worker_id == "WORKERB1"
        rows = s.execute(select(Answer, Trial).join(Trial, Trial.id == Answer.trial_id)
                         .order_by(Trial.position)).all()
        answers = [a for a, _ in rows]
        assert [a.is_demo for a in answers] == [True, False, False]
        assert [a.confidence for a in answers] == [60, 50, 53]
        assert [a.choice_label for a in answers] == [1, leader, 6]
        space, button, waited = answers
        rule = env.definition.score
        for stopped in (space, button):
            assert stopped.reported_video_time is not None and 0 < stopped.reported_video_time < 2.0
            assert stopped.client_space_ms is not None and stopped.space_to_click_ms > 0
            assert stopped.server_stop_elapsed_ms <= stopped.server_elapsed_ms
            assert not stopped.clamped and stopped.time_left_used == stopped.reported_time_left
            assert stopped.score == rule.points(stopped.correct, stopped.time_left_used, 2.0)
        assert button.correct and button.score > 0  # right, and stopped before the end
        assert waited.reported_video_time is None and waited.client_space_ms is None
        assert waited.score == 0 and waited.time_left_used == 0
        for answer, text in zip(answers, feedback, strict=True):
            assert f"The leader was {answer.leader_label}." in text
            assert f"You chose {answer.choice_label}." in text
            assert ("Right!" if answer.correct else "Wrong.") in text
        assert re.search(r"Points: \d+", feedback[1]) and "Practice" in feedback[0]


def test_page_retries_failed_requests_with_the_same_key(live, page) -> None:  # noqa: ANN001
    env, base = live
    seen: list[dict] = []
    failures = {"stop": 1, "answer": 2}

    def flaky(route, request) -> None:  # noqa: ANN001
        kind = request.url.rsplit("/", 1)[1]
        if kind == "answer":
            seen.append(request.post_data_json)
        if failures.get(kind, 0) > 0:
            failures[kind] -= 1
            if kind == "answer" and failures[kind] == 0:
                # The server stores it, but the response is lost on the way back.
                route.fetch()
                route.abort("connectionreset")
            else:
                route.fulfill(status=503, body='{"detail": "down"}', content_type="application/json")
            return
        route.continue_()

    page.route("**/api/trials/*/*", flaky)
    enter_direct(page, base)
    text = play_and_answer(page, "space", 2, 0)
    assert "You chose 2." in text
    with env.db.read() as s:
        answers = s.scalars(select(Answer)).all()
        trial = s.scalars(select(Trial).where(Trial.position == 0)).one()
    assert len(answers) == 1 and answers[0].choice_label == 2
    assert trial.stopped_at is not None  # the stop went through on its retry
    keys = {body["idempotency_key"] for body in seen}
    assert len(seen) == 3 and keys == {answers[0].idempotency_key}


def test_cookie_refused_inside_a_cross_site_frame_then_resumed_in_a_new_tab(live) -> None:  # noqa: ANN001
    """MTurk shows the study in a cross-site iframe. Over plain HTTP the session cookie is
    SameSite=Lax, which Chromium refuses in a cross-site frame: the same situation as a browser that
    blocks third-party cookies. The frame must say so, and its link must resume in a new tab."""
    sync_api = playwright_api()
    env, base = live
    entry = (f"{base}/study/test-study?assignmentId=AFRAME&hitId=HFRAME&workerId=WFRAME"
             f"&turkSubmitTo=https://workersandbox.mturk.com")
    # The HIT page on MTurk's own origin (allowed by frame-ancestors), answered by Playwright.
    # A public page framing 127.0.0.1 trips Chromium's local-network checks, which a real
    # deployment (a public study server) never meets: those checks are switched off here.
    hit = "https://workersandbox.mturk.com/hit"
    with sync_api.sync_playwright() as pw:
        browser = launch(pw, "--disable-features=LocalNetworkAccessChecks,BlockInsecurePrivateNetworkRequests")
        try:
            context = browser.new_context()
            context.route(hit, lambda route: route.fulfill(
                content_type="text/html",
                body=f'<!doctype html><title>HIT</title><iframe id="q" src="{entry}" width="900" height="700"></iframe>'))
            page = context.new_page()
            page.set_default_timeout(15_000)
            page.goto(hit)
            frame = page.frame_locator("#q")
            frame.locator("h1").filter(has_text="did not keep this study").wait_for()
            with context.expect_page() as opened:
                frame.get_by_role("link", name="Open the study in a new tab").click()
            tab = opened.value
            tab.wait_for_load_state()
            assert tab.url.startswith(f"{base}/study/test-study/consent")
            assert "Test consent <b>text</b>." in tab.locator(".consent-text").inner_text()
        finally:
            browser.close()
    with env.db.read() as s:
        participants = s.scalars(select(Participant)).all()
        identity = s.scalars(select(WorkerIdentity)).one()
    assert len(participants) == 1 and identity.worker_id == "WFRAME"  # the same session, resumed
