"""Issue 44: the monitor is served from its last snapshot (with its age), at most one refresh runs
at a time per process and in a worker process, downloads come from a snapshot no older than the
setting allows and run a bounded number at a time (503 with Retry-After beyond)."""

from __future__ import annotations

import asyncio
import csv
import io
import random
import re
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.storage.models import utcnow
from app.web.main import create_app
from tests.app.flow import Person
from tests.app.research_env import play, roomy, simulate
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env

AGE = re.compile(r'id="age" data-age-s="([0-9.]+)"')
ANSWERS = re.compile(r'<tr data-glance="([^"]+)">.*?</tr>', re.S)


@pytest.fixture
def roomy_env(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, sqlite_url, fake_set) as built:
        yield built


def _client(env: Env, **settings: object) -> TestClient:
    app = create_app(env.settings.model_copy(update=settings), env.db)
    client = TestClient(app, raise_server_exceptions=False)
    sign_in(client, "test-researcher-token")
    return client


def _answers_shown(page: str) -> int:
    """The scored answers of every condition in the page's header (the live sample)."""
    total = 0
    for row in re.findall(r'<tr data-glance="[^"]+">(.*?)</tr>', page, re.S):
        total += int(re.findall(r"<td>(\d+)</td>", row)[-1])
    return total


def _scored_in_csv(client: TestClient) -> int:
    response = client.get("/researcher/studies/test-study/export/trials.csv")
    assert response.status_code == 200
    return sum(r["phase"] == "scored" for r in csv.DictReader(io.StringIO(response.text)))


def test_views_are_served_from_the_last_snapshot(roomy_env: Env) -> None:
    env = roomy_env
    simulate(env, seed=3, completed=2)
    with _client(env, monitor_refresh_s=3600.0, monitor_max_age_s=3600.0,
                 export_max_age_s=0.0) as client:
        cache = client.app.state.site.monitor
        first = client.get("/researcher/studies/test-study")
        assert first.status_code == 200 and cache.refreshes == 1
        assert AGE.search(first.text) and "s ago" in first.text
        before = _answers_shown(first.text)
        assert before > 0
        # More answers arrive; the views within the refresh interval show the snapshot's figures
        # and start no new export.
        person = Person(client.app)
        person.begin()
        assert play(person, random.Random(1), 2) == 2
        for _ in range(3):
            again = client.get("/researcher/studies/test-study")
            assert _answers_shown(again.text) == before
        assert cache.refreshes == 1
        # A download waits for a snapshot as of the request: it has the new answers, and so has
        # the page from then on (the same snapshot).
        now = _scored_in_csv(client)
        assert now > before and cache.refreshes == 2
        assert _answers_shown(client.get("/researcher/studies/test-study").text) == now
        as_json = client.get("/researcher/api/studies/test-study/monitor").json()
        assert sum(c["scored_answers"] for c in as_json["conditions"]) == now
        assert as_json["age_s"] >= 0 and all(c["target"] == 10 for c in as_json["conditions"])


def test_a_stale_view_starts_one_refresh_and_does_not_wait(roomy_env: Env) -> None:
    env = roomy_env
    simulate(env, seed=4, completed=1)
    # duty 1: a snapshot is stale as soon as it is as old as it took to build.
    with _client(env, monitor_refresh_s=0.0, monitor_max_age_s=3600.0, monitor_duty=1.0) as client:
        site = client.app.state.site
        client.get("/researcher/studies/test-study")
        assert site.monitor.refreshes == 1
        old = site.monitor.last("test-study")

        async def views() -> list:
            # Eight views at once, each of a snapshot past its refresh age: none waits for the
            # refresh, and they share one.
            return await asyncio.gather(*(site.monitor.snapshot("test-study") for _ in range(8)))

        seen = asyncio.run(views())
        assert all(s is old for s in seen)
        assert len(site.monitor._running) == 1
        _, future = site.monitor._running["test-study"]
        future.result(timeout=120)
        assert site.monitor.refreshes == 2
        assert site.monitor.last("test-study").created_at > old.created_at
        # The worker is a process of its own: the statistics never run on the server's threads.
        import os

        assert site.monitor._pool is not None
        assert all(pid != os.getpid() for pid in site.monitor._pool._processes)


def test_downloads_are_bounded_and_busy_gets_503(roomy_env: Env) -> None:
    env = roomy_env
    simulate(env, seed=5, completed=1)
    with _client(env, download_concurrency=1, export_max_age_s=3600.0) as client:
        cache = client.app.state.site.monitor
        for name in ("export.zip", "summary.csv", "participants.csv", "export.zip"):
            got = client.get(f"/researcher/studies/test-study/export/{name}")
            assert got.status_code == 200, (name, got.text)  # each gave its place back
        zipped = client.get("/researcher/studies/test-study/export/export.zip")
        assert zipped.headers["content-type"] == "application/zip"
        assert int(zipped.headers["content-length"]) == len(zipped.content) > 0
        cache.take_download()  # another download holds the only place
        try:
            busy = client.get("/researcher/studies/test-study/export/trials.csv")
            assert busy.status_code == 503 and busy.headers["retry-after"] == "5"
            assert "Try again" in busy.text
            # The page's figure is not a download: it still comes.
            assert client.get("/researcher/studies/test-study/export/human-study.png").status_code == 200
        finally:
            cache.give_download()
        assert client.get("/researcher/studies/test-study/export/trials.csv").status_code == 200
        missing = client.get("/researcher/studies/test-study/export/repeated-measures.csv")
        assert missing.status_code == 404
        assert client.get("/researcher/studies/test-study/export/trials.csv").status_code == 200


def test_a_slow_study_is_refreshed_less_often(roomy_env: Env) -> None:
    """The worker builds at most monitor_duty of the time: a view starts no refresh of a snapshot
    younger than its build time over the duty, and does once it is older."""
    env = roomy_env
    simulate(env, seed=5, completed=1)
    with _client(env, monitor_refresh_s=0.0, monitor_max_age_s=3600.0, monitor_duty=0.25) as client:
        monitor = client.app.state.site.monitor
        client.get("/researcher/studies/test-study")
        assert monitor.refreshes == 1
        first = monitor.last("test-study")
        age = first.age_s(utcnow())
        # As if it had taken 100 s to build: the next refresh waits until it is 400 s old.
        monitor._latest["test-study"] = replace(first, took_s=100.0)
        page = client.get("/researcher/studies/test-study")
        assert page.status_code == 200 and not monitor._running
        assert "older than 400.0 s asks for new ones" in page.text
        # Built in a fraction of its age so far: the view asks for a new one.
        monitor._latest["test-study"] = replace(first, took_s=age / 8)
        client.get("/researcher/studies/test-study")
        assert len(monitor._running) == 1
        monitor._running["test-study"][1].result(timeout=120)
        assert monitor.refreshes == 2
