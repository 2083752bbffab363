"""``leaderid doctor``: is this machine's configuration ready for a study in production?

Each check reads the settings the site would read (the same environment, so run it with the
service's environment: docs/how-to/deploy.md shows how) and says what is wrong and how to fix it.
A study that starts with one of these wrong loses participants or data before anyone notices: a
short secret, an http:// address (no Secure cookie, so no session inside MTurk's frame), a database
the site cannot reach or has not migrated, several worker processes each counting the per-address
limits on its own, videos still to be built while participants wait, a full disk, a clock that
disagrees with the database server's (the scoring clock and the timestamps come from both).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from app.settings import MIN_SECRET_LENGTH, NEW_SECRET_HINT, Settings

__all__ = ["Finding", "check", "report"]

TEMPLATE_HOST = "study.example.org"  # deploy/leaderid.env.example's placeholder
PREPARE = "leaderid serve --prepare-only"


@dataclass(frozen=True)
class Finding:
    """One check's verdict: ``ok``, what was found, and (when not ok) what to do about it."""

    name: str
    ok: bool
    detail: str
    fix: str = ""


def _ok(name: str, detail: str) -> Finding:
    return Finding(name, True, detail)


def _bad(name: str, detail: str, fix: str) -> Finding:
    return Finding(name, False, detail, fix)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0][:300]


def _mode(settings: Settings) -> Finding:
    if settings.is_development:
        return _bad("mode", "LEADERID_ENV is development (unset)",
                    "set LEADERID_ENV=production: development generates its own secrets and "
                    "serves /openapi.json")
    return _ok("mode", "production")


def _trailing_comments(environ: dict[str, str]) -> list[Finding]:
    """systemd keeps everything after ``=``: ``NAME=value  # note`` sets ``value  # note``."""
    found = []
    for name, value in sorted(environ.items()):
        if (name.startswith("LEADERID_") or name == "DATABASE_URL") and (
                " #" in value or "\t#" in value):
            found.append(_bad(f"{name}", f"the value ends in what looks like a comment: "
                                         f"{value[value.index('#'):][:60]!r}",
                              "put comments on a line of their own: in an EnvironmentFile= "
                              "a # after a value is part of the value"))
    return found


def _secret(value: str | None, name: str) -> Finding:
    if not value:
        return _bad(name, "not set", f"set it (in the environment file) to a value made with "
                                     f"{NEW_SECRET_HINT}")
    if len(value) < MIN_SECRET_LENGTH:
        return _bad(name, f"{len(value)} characters, fewer than {MIN_SECRET_LENGTH}",
                    f"make a longer one: {NEW_SECRET_HINT}")
    return _ok(name, f"set, {len(value)} characters")


def _secrets(settings: Settings) -> list[Finding]:
    key = settings.secret_key.get_secret_value() if settings.secret_key else None
    token = settings.researcher_token.get_secret_value() if settings.researcher_token else None
    found = [_secret(key, "LEADERID_SECRET_KEY"), _secret(token, "LEADERID_RESEARCHER_TOKEN")]
    if key and key == token:
        found.append(_bad("secrets", "the secret key and the researcher token are the same",
                          "give them different values: whoever signs in must not learn the key"))
    return found


def _public_url(settings: Settings) -> list[Finding]:
    name = "LEADERID_PUBLIC_URL"
    url = settings.public_url
    if not url:
        return [_bad(name, "not set", "set it to the HTTPS address participants open, e.g. "
                                      f"https://{TEMPLATE_HOST} (the links and MTurk's "
                                      "ExternalQuestion use it)")]
    parts = urlsplit(url)
    if parts.scheme != "https" or not parts.hostname:
        return [_bad(name, f"{url} is not an https:// address",
                     "serve the site over HTTPS (deploy/Caddyfile) and give its https:// address: "
                     "inside MTurk's frame the session cookie must be Secure")]
    found = [_ok(name, url)]
    if parts.hostname == TEMPLATE_HOST:
        found.append(_bad(name, f"{url} is the template's example name",
                          "give your own domain name, the one in /etc/caddy/Caddyfile"))
    if settings.cookie_secure is False:
        found.append(_bad("LEADERID_COOKIE_SECURE", "false",
                          "remove it: over HTTPS the session cookie must be Secure"))
    return found


def _database(settings: Settings, workers: int, now: Callable[[], float],
              max_skew_s: float) -> list[Finding]:
    from alembic.runtime.migration import MigrationContext
    from alembic.script import ScriptDirectory
    from sqlalchemy import create_engine, text

    from app.storage.migrate import alembic_config

    url = settings.resolved_database_url()
    shown = url.split("@")[-1]
    found = []
    sqlite = url.startswith("sqlite")
    if sqlite and workers > 1:
        found.append(_bad("database", f"SQLite ({shown}) with --workers {workers}",
                          "serve several processes on PostgreSQL only (DATABASE_URL; "
                          "docs/how-to/deploy.md creates the role and database)"))
    if sqlite and not Path(url.removeprefix("sqlite:///")).is_file():
        return [*found, _bad("database", f"{shown} does not exist yet",
                             f"run leaderid migrate (or {PREPARE})")]
    args = {"connect_timeout": 5} if url.startswith("postgresql") else {}
    engine = create_engine(url, connect_args=args)
    try:
        with engine.connect() as conn:
            current = set(MigrationContext.configure(conn).get_current_heads())
            head = set(ScriptDirectory.from_config(alembic_config(url)).get_heads())
            if not current:
                found.append(_bad("migrations", f"{shown} is reachable but not migrated",
                                  f"run leaderid migrate (or {PREPARE})"))
            elif current != head:
                found.append(_bad("migrations", f"at revision {', '.join(sorted(current))}; "
                                                f"the code's head is {', '.join(sorted(head))}",
                                  f"run leaderid migrate (or {PREPARE}) after an upgrade"))
            else:
                found.append(_ok("database", f"{shown}: reachable, at the latest revision "
                                             f"{', '.join(sorted(head))}"))
            if not sqlite:
                found.append(_database_clock(conn, text, now, max_skew_s))
    except Exception as exc:  # noqa: BLE001 - refused, wrong password, no such database: all say so
        found.append(_bad("database", f"{shown} is not reachable: {_first_line(exc)}",
                          "check DATABASE_URL (role, password, host, database name) and that "
                          "PostgreSQL runs"))
    finally:
        engine.dispose()
    if sqlite:
        found.append(_local_clock())
    return found


def _database_clock(conn, text, now: Callable[[], float], max_skew_s: float) -> Finding:  # noqa: ANN001
    """This machine's clock against the database server's, read between two local readings."""
    before = now()
    server = float(conn.execute(text("SELECT EXTRACT(EPOCH FROM clock_timestamp())")).scalar_one())
    after = now()
    skew = server - (before + after) / 2
    detail = (f"this machine's clock and the database server's are {abs(skew):.3f} s apart "
              f"(this one {'behind' if skew > 0 else 'ahead'})")
    if abs(skew) > max_skew_s:
        return _bad("clock", detail + f", more than {max_skew_s:g} s",
                    "synchronise both clocks (systemd-timesyncd or chrony): timestamps come from "
                    "both machines")
    return _ok("clock", detail)


def _local_clock() -> Finding:
    """With SQLite there is no other clock to compare with; ask systemd whether NTP keeps it."""
    if shutil.which("timedatectl"):
        try:
            answer = subprocess.run(["timedatectl", "show", "-p", "NTPSynchronized", "--value"],
                                    capture_output=True, text=True, timeout=5).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            answer = ""
        if answer == "no":
            return _bad("clock", "timedatectl says the clock is not synchronised",
                        "enable time synchronisation: timedatectl set-ntp true")
        if answer == "yes":
            return _ok("clock", "synchronised (timedatectl)")
    return _ok("clock", "SQLite: the database shares this machine's clock (whether NTP keeps it "
                        "right could not be read)")


def _redis(settings: Settings, workers: int) -> Finding:
    if not settings.redis_url:
        if workers > 1:
            return _bad("LEADERID_REDIS_URL", f"not set, with --workers {workers}",
                        f"set it (e.g. redis://127.0.0.1:6379/0): without it each of the {workers} "
                        f"processes counts the per-address limits on its own, and {workers} times "
                        f"as many new sessions get through")
        return _ok("LEADERID_REDIS_URL", "not set (one process counts the limits itself)")
    shown = settings.redis_url.split("@")[-1]
    try:
        import redis

        redis.Redis.from_url(settings.redis_url, socket_connect_timeout=3, socket_timeout=3).ping()
    except Exception as exc:  # noqa: BLE001
        return _bad("LEADERID_REDIS_URL", f"{shown} does not answer: {_first_line(exc)}",
                    "start Redis (apt install redis-server) or correct the URL; the site does "
                    "not start while it does not answer")
    return _ok("LEADERID_REDIS_URL", f"{shown} answers")


def _stimuli(settings: Settings, study_files: list[Path] | None) -> list[Finding]:
    from app.study.definition import load_study_definition
    from app.study.stimulus_set import load_stimulus_set
    from app.study.store import resolve_conditions

    found = []
    for path in study_files or settings.study_files:
        try:
            definition = load_study_definition(path)
        except (ValueError, OSError) as exc:
            found.append(_bad("study file", f"{path}: {_first_line(exc)}",
                              "correct the study file (or LEADERID_STUDY_FILES)"))
            continue
        root = definition.stimuli_dir(settings.stimuli_dir())
        name = f"study {definition.name!r}"
        if not (root / "manifest.json").is_file():
            found.append(_bad(name, f"its videos are not built ({root} has no manifest.json)",
                              f"run {PREPARE} with the service's settings before recruiting; "
                              f"otherwise the first start builds them while participants wait"))
            continue
        try:
            stimuli = load_stimulus_set(root)
        except (ValueError, OSError) as exc:
            found.append(_bad(name, f"its stimulus set is damaged: {_first_line(exc)}",
                              f"delete {root} and run {PREPARE} to build it again"))
            continue
        try:  # the set holds videos for every condition the study names
            resolve_conditions(definition, stimuli)
        except ValueError as exc:
            found.append(_bad(name, f"its stimulus set does not fit it: {_first_line(exc)}",
                              f"correct the study file, or delete {root} and run {PREPARE}"))
            continue
        detail = f"{len(stimuli.entries)} stimuli ready at {root}"
        if definition.seed is not None:
            found.append(_bad(name, f"{detail}, but the file gives seed = {definition.seed}",
                              "remove seed = from the study file so that a secret one is drawn "
                              "(anyone who reads the file could recompute the leaders)"))
        else:
            found.append(_ok(name, detail))
    return found


def _disk(settings: Settings, min_free_gb: float) -> list[Finding]:
    data = settings.data_dir
    if not data.is_dir():
        return [_bad("LEADERID_DATA_DIR", f"{data} does not exist",
                     f"create it, owned by the service's user: install -d -o leaderid -g leaderid "
                     f"{data}")]
    found = []
    if not os.access(data, os.W_OK | os.X_OK):
        found.append(_bad("LEADERID_DATA_DIR", f"{data} is not writable by this user",
                          "run doctor as the service's user, and give that user the folder"))
    free = shutil.disk_usage(data).free / 1e9
    if free < min_free_gb:
        found.append(_bad("disk", f"{free:.1f} GB free at {data}, less than {min_free_gb:g} GB",
                          "free some space or move LEADERID_DATA_DIR: a full disk stops answers "
                          "being stored"))
    else:
        found.append(_ok("disk", f"{free:.1f} GB free at {data}"))
    return found


def check(workers: int = 1, study_files: list[Path] | None = None, min_free_gb: float = 1.0,
          max_clock_skew_s: float = 2.0, environ: dict[str, str] | None = None,
          now: Callable[[], float] = time.time) -> list[Finding]:
    """Every check, in the order of the report; settings that do not even load are one finding."""
    environ = dict(os.environ if environ is None else environ)
    try:
        settings = Settings()
    except Exception as exc:  # noqa: BLE001 - pydantic's message names the setting
        return [_bad("settings", f"they do not load: {exc}",
                     "correct the setting named above (docs/how-to/deploy.md, the environment file)"),
                *_trailing_comments(environ)]
    return [_mode(settings), *_trailing_comments(environ), *_secrets(settings),
            *_public_url(settings), *_database(settings, workers, now, max_clock_skew_s),
            _redis(settings, workers), *_stimuli(settings, study_files),
            *_disk(settings, min_free_gb)]


def report(findings: list[Finding]) -> str:
    """The findings as text: one line each, the fix under each problem, a verdict at the end."""
    lines = []
    for f in findings:
        lines.append(f"{'ok  ' if f.ok else 'FAIL'}  {f.name}: {f.detail}")
        if not f.ok:
            lines.append(f"        fix: {f.fix}")
    problems = sum(not f.ok for f in findings)
    lines.append("")
    lines.append("ready for production." if problems == 0 else
                 f"{problems} problem{'s' if problems > 1 else ''}: fix "
                 f"{'them' if problems > 1 else 'it'} and run leaderid doctor again.")
    return "\n".join(lines)
