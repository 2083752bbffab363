"""The production stack of docs/how-to/deploy.md, run for real on this machine: Caddy from
``deploy/Caddyfile`` terminating TLS with its internal certificate authority on 127.0.0.1, the
unit's ``leaderid serve --workers 2`` in production mode with the settings
``deploy/leaderid.env.example`` gives under systemd's rules, PostgreSQL (a scratch database) and
Redis behind it. What differs from a server is listed in tests/app/caddy_stack.py.

- Chromium, trusting Caddy's root certificate through its NSS database (not by ignoring
  certificate errors), takes a whole MTurk session inside the HIT page of another site (as MTurk
  shows it), through the proxy, and submits the HIT to that site; the session cookie it relies on
  in the third-party frame is ``SameSite=None; Secure``.
- Two clients from 127.0.0.2 and 127.0.0.3 through Caddy are counted apart by the per-address
  limit on new sessions (shared by both worker processes in Redis); the limit holds against a
  forged ``X-Forwarded-For`` sent through Caddy and one sent straight to the app.
- ``leaderid doctor --workers 2`` passes on this stack.
"""

from __future__ import annotations

import shutil
import ssl
import subprocess
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import httpx
import pytest
from sqlalchemy import select

from app.storage.db import Database
from app.storage.models import Answer, Participant, ParticipantStatus, WorkerIdentity
from tests.app.caddy_stack import (
    MTURK_HOST,
    CaddyStack,
    executable,
    nss_home,
    python_command,
    service_command,
    service_environment,
)
from tests.app.chromium import AUTOPLAY, current_leader, finish, play_and_answer, playwright_api
from tests.app.live_server import ServeProcess, free_port
from tests.app.needs import (
    CADDY,
    CHROMIUM,
    PG_SERVER,
    REDIS_SERVER,
    missing,
    pg_admin_url,
    redis_url,
)
from tests.app.scratch_db import create_database, drop_database
from tests.app.study_env import write_study_file

# Generous limits: on a shared, loaded machine the two worker processes take minutes to import.
pytestmark = [pytest.mark.slow, pytest.mark.browser, pytest.mark.postgres, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
ENTRY_LIMIT = 30  # the default: the template does not change it
SANDBOX = f"https://{MTURK_HOST}"


def _requirements() -> tuple[str, str]:
    caddy = executable(CADDY)
    if caddy is None:
        missing(f"Caddy is not installed at {CADDY} (apt-get install -y caddy, or set LEADERID_CADDY)")
    certutil = shutil.which("certutil")
    if certutil is None:
        missing("certutil is not installed (apt-get install -y libnss3-tools)")
    try:
        import redis

        redis.Redis.from_url(redis_url(15), socket_connect_timeout=2).ping()
    except Exception as exc:  # noqa: BLE001
        missing(f"Redis at {REDIS_SERVER} is not usable: {exc}")
    playwright_api()
    return caddy, certutil


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory, fake_set: Path) -> Iterator[SimpleNamespace]:
    caddy_exe, certutil = _requirements()
    folder = tmp_path_factory.mktemp("deploy-stack")
    try:
        database_url = create_database(pg_admin_url(), "leaderid_stack")
    except Exception as exc:  # noqa: BLE001
        missing(f"PostgreSQL at {PG_SERVER} is not usable: {exc}")
    app_port = free_port()
    caddy = CaddyStack(caddy_exe, folder, app_port)
    served = None
    try:
        # The template's study file is FOLDER/who-leads.toml once its paths are this machine's.
        write_study_file(folder / "who-leads.toml", fake_set, per_condition=100)
        env = service_environment(folder, database_url, redis_url(15), caddy.base)
        assert env["LEADERID_ENV"] == "production" and env["LEADERID_DATA_DIR"] == str(folder / "data")
        process_env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(folder),
                       "PYTHONPATH": str(ROOT), **env}
        served = ServeProcess(folder, service_command(app_port), process_env, port=app_port)
        served.start(timeout_s=600)
        caddy.start()
        yield SimpleNamespace(folder=folder, caddy=caddy, served=served, env=process_env,
                              db=Database(database_url), database_url=database_url,
                              home=nss_home(folder, caddy.root_certificate, certutil))
    finally:
        caddy.stop()
        if served is not None:
            served.stop(timeout_s=30)
        drop_database(pg_admin_url(), database_url)


def test_a_whole_mturk_session_in_a_cross_site_frame_through_the_proxy(stack) -> None:  # noqa: ANN001
    sync_api = playwright_api()
    entry = (f"{stack.caddy.base}/study/test-study?assignmentId=ASTACK1&hitId=HSTACK"
             f"&workerId=WSTACK1&turkSubmitTo={SANDBOX}")
    hit = stack.caddy.frame_in_hit_page(entry)
    # Another origin: workersandbox.mturk.com (port 443) is Caddy's second site here.
    rules = f"--host-resolver-rules=MAP {MTURK_HOST}:443 127.0.0.1:{stack.caddy.mturk_port}"
    with sync_api.sync_playwright() as pw:
        # Without the NSS database that trusts Caddy's root, Chromium refuses the site: the
        # session below is verified against that root, not let through.
        stranger = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                      env={"HOME": str(stack.folder / "empty-home"), "PATH": "/usr/bin:/bin"},
                                      args=["--no-sandbox", "--disable-gpu"])
        try:
            with pytest.raises(sync_api.Error, match="ERR_CERT_AUTHORITY_INVALID"):
                stranger.new_page().goto(f"{stack.caddy.base}/static/style.css")
        finally:
            stranger.close()
        browser = pw.chromium.launch(
            executable_path=CHROMIUM, headless=True,
            env={"HOME": str(stack.home), "PATH": "/usr/bin:/bin"},
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking", AUTOPLAY, rules])
        try:
            context = browser.new_context(viewport={"width": 1100, "height": 1000})
            page = context.new_page()
            page.set_default_timeout(60_000)
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            submitted: list[str] = []
            page.on("request", lambda r: r.url.endswith("/mturk/externalSubmit") and
                    submitted.append(r.post_data or ""))
            page.goto(hit)
            frame = page.wait_for_selector("#q").content_frame()
            frame.wait_for_selector("#agree")
            assert "Test consent <b>text</b>." in frame.locator(".consent-text").inner_text()
            frame.click("#agree")
            frame.wait_for_selector("#check")
            frame.check("input[name=q_stop][value='0']")
            frame.click("#check-submit")
            frame.wait_for_selector("#task")
            frame.wait_for_selector("#trial-label:has-text('Practice 1 of 1')")
            play_and_answer(frame, "button", 1, 0)
            for n in (1, 2):
                frame.click("#next")
                frame.wait_for_function("n => document.getElementById('trial-label').textContent"
                                        ".startsWith('Video ' + n + ' of 2')", arg=n)
                play_and_answer(frame, "button", current_leader(stack), 0)
            frame.click("#next")
            code = finish(frame, "Watched through the proxy.")
            cookies = [c for c in context.cookies() if c["name"] == "leaderid_session"]
            with page.expect_request(f"{SANDBOX}/mturk/externalSubmit"):
                frame.click("#mturk-submit button")
            frame.wait_for_selector("text=HIT submitted")
        finally:
            browser.close()
    assert not errors, errors
    # The cookie the frame kept its session with: only SameSite=None; Secure crosses sites.
    assert len(cookies) == 1 and cookies[0]["sameSite"] == "None" and cookies[0]["secure"]
    assert cookies[0]["domain"] == "localhost"
    assert len(submitted) == 1 and "assignmentId=ASTACK1" in submitted[0]
    assert f"completion_code={code}" in submitted[0]
    with stack.db.read() as s:
        identity = s.scalars(select(WorkerIdentity).where(WorkerIdentity.worker_id == "WSTACK1")).one()
        participant = s.get(Participant, identity.participant_id)
        answers = s.scalars(select(Answer).where(Answer.participant_id == participant.id)).all()
        assert participant.status == ParticipantStatus.COMPLETED and participant.completion_code == code
        assert len(answers) == 3 and sum(a.correct for a in answers if not a.is_demo) == 2


def _client(source: str, via_proxy: bool, root: Path) -> httpx.Client:
    """A client whose connections leave from ``source`` (a loopback address), trusting only
    Caddy's root when it goes through the proxy."""
    verify = ssl.create_default_context(cafile=str(root)) if via_proxy else True
    return httpx.Client(transport=httpx.HTTPTransport(local_address=source, verify=verify),
                        timeout=30)


def _newcomer(client: httpx.Client, base: str, n: int, **headers: str) -> int:
    response = client.get(f"{base}/study/test-study", headers=headers, params={
        "assignmentId": f"A{n}", "hitId": "HLIMIT", "workerId": f"W{n}", "turkSubmitTo": SANDBOX})
    return response.status_code


def test_two_source_addresses_are_counted_apart_and_a_forged_header_is_not_believed(stack) -> None:  # noqa: ANN001
    base, root = stack.caddy.base, stack.caddy.root_certificate
    with pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY_FAILED"):
        httpx.get(f"{base}/static/style.css")  # without Caddy's root, nothing is trusted
    first = _client("127.0.0.2", True, root)
    second = _client("127.0.0.3", True, root)
    direct = _client("127.0.0.2", False, root)
    try:
        codes = [_newcomer(first, base, 1000 + n) for n in range(ENTRY_LIMIT)]
        assert codes == [303] * ENTRY_LIMIT, codes
        assert _newcomer(first, base, 2000) == 429
        # Caddy replaces a client's X-Forwarded-For with the address it sees.
        assert _newcomer(first, base, 2001, **{"X-Forwarded-For": "198.51.100.7"}) == 429
        # The other address has its own count.
        assert _newcomer(second, base, 3000) == 303
        # Straight to the app (not via Caddy) from 127.0.0.2: the header is not believed, so the
        # request counts as 127.0.0.2's, which has used its limit.
        app = stack.served.base
        assert _newcomer(direct, app, 4000, **{"X-Forwarded-For": "198.51.100.8"}) == 429
    finally:
        for client in (first, second, direct):
            client.close()
    with stack.db.read() as s:
        workers = set(s.scalars(select(WorkerIdentity.worker_id)).all())
    assert {f"W{1000 + n}" for n in range(ENTRY_LIMIT)} | {"W3000"} <= workers
    assert not workers & {"W2000", "W2001", "W4000"}
    log = (stack.folder / "data" / "logs" / "site.log").read_text()
    assert "refused a new session" in log


def test_doctor_passes_on_the_stack(stack) -> None:  # noqa: ANN001
    result = subprocess.run([*python_command(), "doctor", "--workers", "2"], cwd=stack.folder,
                            env=stack.env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "ready for production." in result.stdout
    assert "FAIL" not in result.stdout
