"""What a test does when something it needs is not on this machine: skip it on a developer's
machine, but fail it under CI (``CI=true``) or with ``LEADERID_REQUIRE_ALL=1``, where a missing
PostgreSQL, Chromium, Redis, Caddy or ruff means the run proves less than it claims (``.ci/run`` sets
both).

Where the tests look for each dependency (so that a run can be pointed elsewhere, or at nothing, to
check that a missing one fails the run):

- ``LEADERID_TEST_PG``: the PostgreSQL server, ``postgresql+psycopg://postgres@127.0.0.1:5432``
  (no database name; the tests create their own databases from the ``test`` one);
- ``LEADERID_CHROMIUM``: the Chromium executable, ``/usr/bin/chromium``;
- ``LEADERID_TEST_REDIS``: the Redis server, ``redis://127.0.0.1:6379`` (database 15 is used);
- ``LEADERID_CADDY``: the Caddy executable, ``/usr/bin/caddy`` (Debian's ``caddy`` package), and
  ``certutil`` (``libnss3-tools``) on ``PATH``, for the deployment test;
- ``ruff`` on ``PATH``.
"""

from __future__ import annotations

import os

import pytest

__all__ = ["CADDY", "CHROMIUM", "PG_SERVER", "REDIS_SERVER", "in_ci", "missing", "pg_admin_url",
           "pg_database_url", "redis_url", "require_all"]

TRUE = ("true", "1", "yes")
PG_SERVER = os.environ.get("LEADERID_TEST_PG", "postgresql+psycopg://postgres@127.0.0.1:5432").rstrip("/")
CHROMIUM = os.environ.get("LEADERID_CHROMIUM", "/usr/bin/chromium")
REDIS_SERVER = os.environ.get("LEADERID_TEST_REDIS", "redis://127.0.0.1:6379").rstrip("/")
CADDY = os.environ.get("LEADERID_CADDY", "/usr/bin/caddy")


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in TRUE


def require_all() -> bool:
    """Whether a missing dependency fails the test (CI, or ``LEADERID_REQUIRE_ALL=1``)."""
    return in_ci() or os.environ.get("LEADERID_REQUIRE_ALL", "").lower() in TRUE


def missing(reason: str) -> None:
    """Skip (or, under CI / LEADERID_REQUIRE_ALL, fail) the running test because ``reason``."""
    if require_all():
        pytest.fail(f"{reason} (CI=true or LEADERID_REQUIRE_ALL=1: a missing dependency fails the "
                    f"run instead of skipping)", pytrace=False)
    pytest.skip(reason)


def pg_admin_url() -> str:
    return f"{PG_SERVER}/test"


def pg_database_url(name: str) -> str:
    return f"{PG_SERVER}/{name}"


def redis_url(db: int = 15) -> str:
    return f"{REDIS_SERVER}/{db}"
