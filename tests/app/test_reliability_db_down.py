"""The database goes away: with PostgreSQL unreachable the API answers 503 (JSON detail,
Retry-After), people get a "please wait, retrying" page, nothing crashes, and the session carries on
when the database is back.

PostgreSQL itself is never stopped: the site talks to it through a small asyncio TCP proxy that the
test cuts (every connection reset and the port closed, or the port open but silent, like a database
behind a dead network) and restores.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import func, select
from sqlalchemy.engine import make_url

from app.storage.models import Answer, Participant, ParticipantStatus
from app.web.errors import DB_DOWN
from tests.app.flow import Person
from tests.app.live_server import free_port
from tests.app.scratch_db import empty_database
from tests.app.study_env import build_env

pytestmark = pytest.mark.postgres


class TcpProxy:
    """Forwards 127.0.0.1:``port`` to PostgreSQL; ``cut()`` resets every connection and closes the
    port (or, ``silent``, keeps accepting but forwards nothing); ``restore()`` reopens it."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.port = free_port()
        self.silent = False
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.server: asyncio.AbstractServer | None = None
        self.writers: set[asyncio.StreamWriter] = set()
        self.accepted = 0

    def _run(self, coro) -> object:  # noqa: ANN001
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout=10)

    async def _pipe(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while data := await reader.read(65536):
                writer.write(data)
                await writer.drain()
        except (ConnectionError, OSError):
            pass
        finally:
            writer.close()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.accepted += 1
        self.writers.add(writer)
        if self.silent:
            return  # accepted, never answered
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target_port)
        except OSError:
            writer.close()
            return
        self.writers.add(up_writer)
        await asyncio.gather(self._pipe(reader, up_writer), self._pipe(up_reader, writer))

    async def _start(self) -> None:
        self.server = await asyncio.start_server(self._handle, "127.0.0.1", self.port,
                                                 reuse_address=True)

    async def _cut(self, keep_listening: bool) -> None:
        if not keep_listening and self.server is not None:
            self.server.close()
            self.server = None
        for writer in list(self.writers):
            writer.transport.abort()
        self.writers.clear()

    def restore(self) -> None:
        self.silent = False
        if self.server is None:
            self._run(self._start())

    def cut(self, silent: bool = False) -> None:
        self.silent = silent
        self._run(self._cut(keep_listening=silent))
        if silent and self.server is None:
            self._run(self._start())

    def close(self) -> None:
        self._run(self._cut(keep_listening=False))
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=5)


@pytest.fixture
def proxied_env(tmp_path: Path, pg_url: str, fake_set: Path) -> Iterator[tuple]:
    empty_database(pg_url)
    target = make_url(pg_url)
    proxy = TcpProxy(target.port or 5432)
    proxy.restore()
    url = target.set(port=proxy.port).render_as_string(hide_password=False)
    env = build_env(tmp_path, url, fake_set)
    with env.client:
        yield env, proxy
    env.db.dispose()
    proxy.close()


def _api_down(response) -> None:  # noqa: ANN001
    assert response.status_code == 503, response.text
    assert response.json() == {"detail": DB_DOWN}
    assert int(response.headers["retry-after"]) > 0


def _page_down(response) -> None:  # noqa: ANN001
    assert response.status_code == 503, response.text
    assert "Please wait" in response.text and "Retrying" in response.text
    assert '<meta http-equiv="refresh"' in response.text  # the page retries by itself
    assert "Traceback" not in response.text and int(response.headers["retry-after"]) > 0


@pytest.mark.parametrize("silent", [False, True], ids=["port-closed", "network-silent"])
def test_database_outage_gives_503_and_the_session_carries_on(proxied_env, silent: bool,
                                                              caplog: pytest.LogCaptureFixture) -> None:  # noqa: ANN001
    env, proxy = proxied_env
    person = Person(env.client.app)
    person.begin()
    first = person.trial().json()["trial"]
    assert person.answer(first["token"], 1).status_code == 200
    current = person.trial().json()["trial"]
    assert person.client.get(current["video"]["webm"]).status_code == 200

    caplog.set_level(logging.WARNING)
    proxy.cut(silent=silent)
    started = time.monotonic()
    _api_down(person.answer(current["token"], 2, key="kept-during-outage"))
    _page_down(person.get("/task"))
    if silent:
        # Each request gave up after the connect timeout (5 s) instead of hanging.
        assert proxy.accepted > 0 and time.monotonic() - started < 2 * 10
    else:
        _api_down(person.trial())
        _api_down(person.client.get(person.base + "/api/state"))
        _api_down(person.stop(current["token"]))
        _page_down(Person(env.client.app).enter_mturk())            # a newcomer
        _page_down(person.post_form("/questionnaire", {"csrf_token": person.csrf,
                                                       "a_differences": "x"}))
    # The question video needs no database: the participant can keep watching.
    assert person.client.get(current["video"]["webm"]).status_code == 200
    assert person.client.get("/static/task.js").status_code == 200

    proxy.restore()
    retried = person.answer(current["token"], 2, key="kept-during-outage")
    assert retried.status_code == 200, retried.text
    assert retried.json()["replayed"] is False and retried.json()["choice"] == 2
    again = person.answer(current["token"], 2, key="kept-during-outage")
    assert again.json()["replayed"] is True
    person.play_all()
    assert person.questionnaire().status_code == 303
    assert "completion-code" in person.follow("/done").text
    with env.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Answer)) == env.study.total_trials
        assert s.scalar(select(Participant.status)) == ParticipantStatus.COMPLETED
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert errors == [], [r.getMessage() for r in errors]
    assert any("database unavailable" in r.getMessage() for r in caplog.records)


def test_connections_killed_under_the_pool_are_replaced_without_an_error(proxied_env) -> None:  # noqa: ANN001
    """The pool does not ping before each transaction (a round trip per request): a connection
    that died while idle (database restarted, proxy reset) fails once, the pool is renewed and the
    request is retried on a fresh connection, so the participant never sees it."""
    env, proxy = proxied_env
    person = Person(env.client.app)
    person.begin()
    first = person.trial().json()["trial"]
    assert env.db.engine.pool.checkedin() >= 1  # idle pooled connections to be killed
    proxy.cut()
    proxy.restore()  # every pooled connection is dead now; the database is reachable again
    answered = person.answer(first["token"], 1, key="after-reset")
    assert answered.status_code == 200, answered.text
    assert answered.json()["replayed"] is False
    proxy.cut()
    proxy.restore()
    assert person.trial().status_code == 200  # a write path
    proxy.cut()
    proxy.restore()
    assert person.client.get(person.base + "/api/state").status_code == 200
    proxy.cut()
    proxy.restore()
    assert person.get("/next").status_code == 303  # a read path
    with env.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Answer)) == 1
