"""Issue 44: a large study's participant list is not sent with every monitor view. Up to
``INLINE_ROWS`` participants it comes with the page, unfolded; beyond, the page sends the list
folded and empty, and the rows are fetched from ``/researcher/studies/<slug>/participants``
(from the same snapshot, no database read) only when the researcher unfolds it, in Chromium too."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from app.researcher.snapshot import INLINE_ROWS
from app.security import pseudonym
from app.storage.models import Participant
from tests.app.chromium import launch, playwright_api
from tests.app.flow import Person
from tests.app.live_server import serving
from tests.app.research_env import roomy
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env, build_env

ROW = re.compile(r'<tr data-participant="(\w+)">')
PEOPLE = INLINE_ROWS + 3
TOKEN = "test-researcher-token"


def _enter(env: Env, n: int) -> set[str]:
    """``n`` participants through consent and the check; their ids as the exports write them."""
    for _ in range(n):
        Person(env.client.app).begin()
    secret = env.client.app.state.site.secret
    with env.db.read() as session:
        ids = {pseudonym(secret, public_id)
               for public_id in session.scalars(select(Participant.public_id))}
    assert len(ids) == n
    return ids


@pytest.fixture
def crowded(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[tuple[Env, set[str]]]:
    with roomy(tmp_path, sqlite_url, fake_set, per_condition=PEOPLE) as env:
        yield env, _enter(env, PEOPLE)


def test_a_small_list_comes_with_the_page(tmp_path: Path, sqlite_url: str, fake_set: Path) -> None:
    with roomy(tmp_path, sqlite_url, fake_set) as env:
        ids = _enter(env, 3)
        assert sign_in(env.client, TOKEN).status_code == 303
        page = env.client.get("/researcher/studies/test-study").text
    assert set(ROW.findall(page)) == ids
    assert '<details id="participants-list" open>' in page
    assert "data-src=" not in page


def test_a_long_list_is_fetched_only_when_asked_for(crowded: tuple[Env, set[str]]) -> None:
    env, ids = crowded
    assert sign_in(env.client, TOKEN).status_code == 303
    page = env.client.get("/researcher/studies/test-study")
    assert page.status_code == 200
    # Folded, without a single row, and saying where the list is.
    assert ROW.findall(page.text) == []
    assert f"Participants ({PEOPLE})" in page.text
    assert 'data-src="/researcher/studies/test-study/participants"' in page.text
    assert "open" not in re.search(r"<details id=\"participants-list\"[^>]*>", page.text).group(0)
    assert '<script src="/static/monitor.js' in page.text

    fragment = env.client.get("/researcher/studies/test-study/participants?fragment=1")
    assert fragment.status_code == 200 and fragment.headers["content-type"].startswith("text/html")
    assert set(ROW.findall(fragment.text)) == ids
    assert "<html" not in fragment.text and "X-Snapshot-Age".lower() in fragment.headers
    # Without ?fragment=1: a page of its own, with the same rows, for a browser without scripts.
    whole = env.client.get("/researcher/studies/test-study/participants")
    assert whole.status_code == 200 and "<html" in whole.text
    assert set(ROW.findall(whole.text)) == ids


def test_the_list_needs_the_sign_in(crowded: tuple[Env, set[str]]) -> None:
    env, _ = crowded
    for url in ("/researcher/studies/test-study/participants",
                "/researcher/studies/test-study/participants?fragment=1"):
        response = env.client.get(url)
        assert response.status_code == 401 and "data-participant" not in response.text
    assert sign_in(env.client, TOKEN).status_code == 303
    missing = env.client.get("/researcher/studies/no-such-study/participants?fragment=1")
    assert missing.status_code == 404 and "Traceback" not in missing.text


@pytest.mark.browser
def test_unfolding_loads_the_list_in_chromium(tmp_path: Path, sqlite_url: str,
                                              fake_set: Path) -> None:
    sync_api = playwright_api()
    env = build_env(tmp_path, sqlite_url, fake_set, per_condition=PEOPLE)
    with serving(env) as (env, base), sync_api.sync_playwright() as pw:
        ids = _enter(env, PEOPLE)
        browser = launch(pw)
        page = browser.new_page()
        page.set_default_timeout(15_000)
        problems: list[str] = []
        page.on("pageerror", lambda exc: problems.append(str(exc)))
        page.on("console", lambda m: m.type == "error" and problems.append(m.text))
        fetched: list[str] = []
        page.on("request", lambda r: "/participants" in r.url and fetched.append(r.url))
        page.goto(f"{base}/researcher/sign-in")
        page.fill("#token", TOKEN)
        page.click("#sign-in")
        page.goto(f"{base}/researcher/studies/test-study")
        assert page.locator("#participants-list").get_attribute("open") is None
        assert page.locator("tr[data-participant]").count() == 0 and fetched == []

        page.click("#participants-list > summary")
        page.wait_for_selector("tr[data-participant]")
        shown = set(page.locator("tr[data-participant]").evaluate_all(
            "rows => rows.map(r => r.dataset.participant)"))
        assert shown == ids and len(fetched) == 1

        # The page's refresh keeps the list unfolded, and loads it again.
        page.reload()
        page.wait_for_selector("tr[data-participant]")
        assert page.locator("#participants-list").get_attribute("open") is not None
        assert page.locator("tr[data-participant]").count() == PEOPLE and len(fetched) == 2
        # Folded again, it stays folded through a reload and fetches nothing.
        page.click("#participants-list > summary")
        page.reload()
        page.wait_for_load_state("load")
        assert page.locator("tr[data-participant]").count() == 0 and len(fetched) == 2
        browser.close()
    assert problems == []
