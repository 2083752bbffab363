"""Settings of the study site, read once from environment variables and an optional ``.env``.

``LEADERID_DATA_DIR`` (default ``./data``) holds the SQLite database, the stimulus sets and the
generated development secrets. ``DATABASE_URL`` (or ``LEADERID_DATABASE_URL``) switches to
PostgreSQL: ``postgresql://…`` is rewritten to the psycopg 3 driver (``postgresql+psycopg://…``).
Outside development (``LEADERID_ENV=production``) the secret key and the researcher token must be
given explicitly (at least 32 characters each); the generated development ones are refused.
"""

from __future__ import annotations

import json
import secrets
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AliasChoices, Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from app.paths import DEFAULT_STUDY_FILE

__all__ = ["Settings", "get_settings", "normalise_database_url"]

DEV_SECRET_FILE = "secret_key"
DEV_TOKEN_FILE = "researcher_token"
# Outside development the secret key and the researcher token must be at least this long.
MIN_SECRET_LENGTH = 32
NEW_SECRET_HINT = "python -c 'import secrets; print(secrets.token_urlsafe(32))'"


def normalise_database_url(url: str) -> str:
    """``postgres://`` and ``postgresql://`` URLs use psycopg 3; anything else is left alone."""
    for prefix in ("postgres://", "postgresql://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix):]
    return url


class Settings(BaseSettings):
    """Everything configurable about a running site (one instance, read through ``get_settings``)."""

    model_config = SettingsConfigDict(env_prefix="LEADERID_", env_file=".env", extra="ignore")

    # development: generated secrets in the data folder, /openapi.json served, loopback only
    # unless --dev; production (a real study): LEADERID_SECRET_KEY and LEADERID_RESEARCHER_TOKEN
    # must be set, at least 32 characters each.
    env: Literal["development", "production"] = "development"
    # The SQLite database (without DATABASE_URL), the stimulus sets, secrets.json and the logs.
    data_dir: Path = Path("data")
    # PostgreSQL (postgresql://USER:PASSWORD@HOST:PORT/DB, run with the psycopg 3 driver); unset:
    # SQLite in the data folder.
    database_url: str | None = Field(
        default=None, validation_alias=AliasChoices("DATABASE_URL", "LEADERID_DATABASE_URL"))
    # Key of the CSRF tokens, media aliases and export pseudonyms (generated in development).
    secret_key: SecretStr | None = None
    # The researcher sign-in token (generated in development, kept in DATA_DIR/researcher_token).
    researcher_token: SecretStr | None = None
    # The study files to serve, comma-separated (a.toml,b.toml) or a JSON list; the comma form
    # means the same to systemd's EnvironmentFile= and to a shell, where a JSON list's quotes
    # get lost.
    study_files: Annotated[list[Path], NoDecode] = Field(default_factory=lambda: [DEFAULT_STUDY_FILE])
    # None: Secure cookies exactly when the request came over HTTPS (behind a proxy, run uvicorn
    # with --proxy-headers so the scheme is right).
    cookie_secure: bool | None = None
    # MTurk hosts a completion form may be posted to (comma-separated or a JSON list); development
    # also accepts any http(s) host so a local test link works.
    turk_submit_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: ["www.mturk.com", "workersandbox.mturk.com"])
    # The site's public address (https://HOST): the links serve prints, and an Origin it accepts.
    public_url: str | None = None
    # Prolific's researcher API (``leaderid prolific …``): the token from PROLIFIC_TOKEN, the base
    # URL from LEADERID_PROLIFIC_API_URL (tests point it at a local fake of the API).
    prolific_token: SecretStr | None = Field(
        default=None, validation_alias=AliasChoices("PROLIFIC_TOKEN", "LEADERID_PROLIFIC_TOKEN"))
    prolific_api_url: str = "https://api.prolific.com"
    # Database connections each server process keeps open.
    db_pool_size: int = 20
    # Bodies larger than max_body_bytes get 413; at most entry_rate_limit new sessions per address
    # in entry_rate_window_s seconds (0: no limit); see app/web/limits.py.
    max_body_bytes: int = 256 * 1024
    entry_rate_limit: int = 30
    entry_rate_window_s: float = 3600.0
    # Redis (redis://HOST:PORT/DB) for the per-address limits, so that every server process of
    # ``--workers N`` counts against one limit; None: each process counts on its own. Keys start
    # with ``redis_prefix`` (two sites on one Redis need two prefixes).
    redis_url: str | None = None
    redis_prefix: str = Field(default="leaderid", pattern=r"^[A-Za-z0-9_.:-]{1,64}$")
    # Connections a server process may open beyond db_pool_size at a peak.
    db_max_overflow: int = 20
    # Wrong researcher tokens per address in sign_in_window_s seconds before sign-in is refused to
    # it (sign_in_limit; 0: no limit).
    sign_in_limit: int = Field(default=10, ge=0)
    sign_in_window_s: float = Field(default=900.0, gt=0)
    # Transactions one server process runs at once on PostgreSQL (0: no limit). The work of a
    # request is mostly Python under one GIL, so more at once only interleaves them: each takes
    # longer and none finishes sooner. Requests beyond this wait in arrival order.
    db_concurrency: int = Field(default=4, ge=0)
    # The researcher's monitor is served from the last snapshot of the study (built in a worker
    # process, app/researcher/monitor_cache.py): a view of one older than monitor_refresh_s
    # starts a new one in the background; a view waits only for one older than
    # monitor_max_age_s, a download for one older than export_max_age_s. Downloads run
    # download_concurrency at a time (one more gets 503 and Retry-After).
    monitor_refresh_s: float = Field(default=5.0, ge=0)
    monitor_max_age_s: float = Field(default=600.0, ge=0)
    export_max_age_s: float = Field(default=120.0, ge=0)
    download_concurrency: int = Field(default=2, ge=1)
    # At most this share of the time goes to building snapshots while a researcher watches: the
    # next refresh starts no sooner than (the last one's build time / monitor_duty) after the last
    # one began, so a study that takes 4 s to read is refreshed every 16 s at most (0.25), and a
    # researcher who keeps the monitor open never keeps a core busy.
    monitor_duty: float = Field(default=0.25, gt=0, le=1)
    # Niceness the monitor's worker process adds to the server's (0-19): the participants first
    # (at 19 it gets the CPU only while the server leaves it: measured in docs/benchmarks.md).
    monitor_worker_nice: int = Field(default=19, ge=0, le=19)
    # Pause the monitor's worker process (SIGSTOP / SIGCONT) while a participant's request is
    # being served, so that building the figures never slows an answer, even where niceness
    # cannot help (two vCPUs on one physical core); see app/researcher/worker_gate.py.
    monitor_give_way: bool = True
    # Where snapshots are built: "process" (a worker process of its own); "thread" builds them on
    # a thread of the server process, kept to compare with (benchmarks/bench_monitor.py --worker
    # thread): the statistics then hold the GIL that the participants' answers need.
    monitor_worker: Literal["process", "thread"] = "process"

    @field_validator("study_files", "turk_submit_hosts", mode="before")
    @classmethod
    def _list(cls, value: Any) -> Any:
        if not isinstance(value, str):
            return value
        text = value.strip()
        if text.startswith("["):
            try:
                return json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{text[:80]!r} starts like a JSON list but is not one ({exc}); "
                                 f"write a comma-separated list instead (a,b)") from None
        return [part.strip() for part in text.split(",") if part.strip()]

    @field_validator("database_url")
    @classmethod
    def _normalise(cls, value: str | None) -> str | None:
        return normalise_database_url(value) if value else None

    @property
    def is_development(self) -> bool:
        return self.env == "development"

    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'leaderid.sqlite3').resolve()}"

    def stimuli_dir(self) -> Path:
        return self.data_dir / "stimuli"

    def _dev_secret(self, name: str) -> str:
        path = self.data_dir / name
        if path.is_file():
            return path.read_text().strip()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        value = secrets.token_urlsafe(24)
        path.write_text(value + "\n")
        path.chmod(0o600)
        return value

    def _given(self, value: SecretStr | None, name: str) -> str | None:
        if value is None or not value.get_secret_value():
            return None
        given = value.get_secret_value()
        if not self.is_development and len(given) < MIN_SECRET_LENGTH:
            raise ValueError(f"{name} is {len(given)} characters long; outside development it must "
                             f"be at least {MIN_SECRET_LENGTH} (e.g. {name}=$({NEW_SECRET_HINT}))")
        return given

    def secret(self) -> str:
        """The key for CSRF tokens and pseudonymous ids; generated (and kept) in development."""
        given = self._given(self.secret_key, "LEADERID_SECRET_KEY")
        if given is not None:
            return given
        if not self.is_development:
            raise ValueError(
                "LEADERID_SECRET_KEY is not set; outside development a secret key must be given "
                f"(e.g. LEADERID_SECRET_KEY=$({NEW_SECRET_HINT}))")
        return self._dev_secret(DEV_SECRET_FILE)

    def researcher_secret(self) -> str:
        """The researcher sign-in token; generated (and kept) in development."""
        given = self._given(self.researcher_token, "LEADERID_RESEARCHER_TOKEN")
        if given is not None:
            return given
        if not self.is_development:
            raise ValueError("LEADERID_RESEARCHER_TOKEN is not set; outside development a researcher "
                             f"sign-in token of at least {MIN_SECRET_LENGTH} characters must be "
                             f"given (e.g. LEADERID_RESEARCHER_TOKEN=$({NEW_SECRET_HINT}))")
        return self._dev_secret(DEV_TOKEN_FILE)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
