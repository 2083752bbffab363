"""The browser cases of issue 19 in real Chromium (Playwright): where the done page's completion
form may post (CSP ``form-action``), a crafted ``turkSubmitTo``, and another site's page posting
to ``/start`` over plain HTTP."""

from __future__ import annotations

import re

import httpx
import pytest
from sqlalchemy import func, select

from app.storage.models import Participant, ParticipantStatus, WorkerIdentity, utcnow
from tests.app.chromium import launch, playwright_api
from tests.app.flow import START

pytestmark = [pytest.mark.browser, pytest.mark.slow]

# A public page framing or posting to 127.0.0.1 trips Chromium's local-network checks, which a real
# deployment (a public study server) never meets; they are switched off, as in test_browser.py.
NO_LOCAL_CHECKS = "--disable-features=LocalNetworkAccessChecks,BlockInsecurePrivateNetworkRequests"


def _finish_in_database(env, submit_to: str) -> str:  # noqa: ANN001
    """Mark the one participant completed (as after the questionnaire) with ``submit_to`` stored."""
    with env.db.write() as s:
        participant = s.scalars(select(Participant)).one()
        participant.status = ParticipantStatus.COMPLETED
        participant.completion_code = "T-CODE1234"
        participant.completed_at = utcnow()
        s.scalars(select(WorkerIdentity)).one().turk_submit_to = submit_to
    return "T-CODE1234"


def test_the_completion_form_posts_only_to_mturk(live) -> None:  # noqa: ANN001
    env, base = live
    sync_api = playwright_api()
    with sync_api.sync_playwright() as pw:
        browser = launch(pw)
        try:
            context = browser.new_context()
            page = context.new_page()
            page.set_default_timeout(15_000)
            posted: list[tuple[str, str]] = []

            def catch(route, request) -> None:  # noqa: ANN001
                posted.append((request.url, request.post_data or ""))
                route.fulfill(content_type="text/html", body="<h1>received</h1>")

            context.route("https://evil.example/**", catch)
            context.route("https://workersandbox.mturk.com/**", catch)
            # The bypass of finding 2 in the entry link: refused with a page, nothing stored.
            page.goto(f"{base}/study/test-study?assignmentId=ABYPASS&hitId=H1&workerId=WBYPASS"
                      "&turkSubmitTo=https://evil.example%5C@www.mturk.com")
            assert "turkSubmitTo" in page.locator("main").inner_text()
            with env.db.read() as s:
                assert s.scalar(select(func.count()).select_from(Participant)) == 0
            # A participant whose stored submit address is not MTurk's (as the bypass stored it
            # before the fix): Chromium refuses to send the form there (CSP form-action).
            page.goto(f"{base}/study/test-study?assignmentId=AFORM&hitId=H1&workerId=WFORM"
                      "&turkSubmitTo=https://workersandbox.mturk.com")
            page.wait_for_selector("#agree")
            code = _finish_in_database(env, "https://evil.example")
            page.goto(f"{base}/study/test-study/done")
            assert page.locator("#mturk-submit").get_attribute("action") == \
                "https://evil.example/mturk/externalSubmit"
            page.evaluate("""() => { window.violations = [];
                document.addEventListener('securitypolicyviolation',
                  e => window.violations.push(e.violatedDirective + ' ' + e.blockedURI)); }""")
            page.click("#mturk-submit button", no_wait_after=True)
            page.wait_for_function("() => window.violations.length > 0")
            violations = page.evaluate("() => window.violations")
            assert any(v.startswith("form-action") and "evil.example" in v for v in violations)
            page.wait_for_timeout(500)
            assert posted == [] and page.url == f"{base}/study/test-study/done"
            # The real MTurk host: the form goes, with the assignment and the code.
            _finish_in_database(env, "https://workersandbox.mturk.com")
            page.goto(f"{base}/study/test-study/done")
            with page.expect_navigation():
                page.click("#mturk-submit button")
            assert page.url == "https://workersandbox.mturk.com/mturk/externalSubmit"
            assert len(posted) == 1
            url, body = posted[0]
            assert "assignmentId=AFORM" in body and f"completion_code={code}" in body
        finally:
            browser.close()


def test_another_sites_post_to_start_leaves_the_participant_where_they_were(live) -> None:  # noqa: ANN001
    env, base = live
    sync_api = playwright_api()
    # The attacker's page carries a start token (the welcome page is public) and posts it.
    token = START.search(httpx.get(f"{base}/study/test-study").text).group(1)
    attack = (f'<!doctype html><title>win a prize</title><form id="f" method="post" '
              f'action="{base}/study/test-study/start"><input type="hidden" name="start_token" '
              f'value="{token}"></form><script>document.getElementById("f").submit()</script>')
    with sync_api.sync_playwright() as pw:
        browser = launch(pw, NO_LOCAL_CHECKS)
        try:
            context = browser.new_context()
            context.route("http://evil.example/", lambda route: route.fulfill(
                content_type="text/html", body=attack))
            page = context.new_page()
            page.set_default_timeout(15_000)
            page.goto(f"{base}/study/test-study")
            page.click("#start")
            page.click("#agree")
            page.wait_for_selector("#check")  # consented: at the instructions
            cookie_before = [c["value"] for c in context.cookies() if c["name"] == "leaderid_session"]
            # Over plain HTTP the cookie is SameSite=Lax, so the cross-site POST goes without it.
            page.goto("http://evil.example/", wait_until="commit")
            page.wait_for_url(re.compile(re.escape(base) + r"/study/test-study/.*"))
            page.wait_for_selector("main h1")
            cookie_after = [c["value"] for c in context.cookies() if c["name"] == "leaderid_session"]
            assert cookie_after == cookie_before and len(cookie_after) == 1  # not replaced
            assert page.url.endswith("/start")
            assert "came from another web site" in page.locator("main").inner_text()
            # Back to the study: still at the instructions, not sent back to consent.
            page.goto(f"{base}/study/test-study/next")
            page.wait_for_selector("#check")
            assert page.url.endswith("/study/test-study/instructions")
        finally:
            browser.close()
    with env.db.read() as s:
        people = s.scalars(select(Participant)).all()
    assert len(people) == 1 and people[0].status == ParticipantStatus.IN_PROGRESS
