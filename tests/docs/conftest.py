"""The docs tests borrow the study-site tests' fixtures: the small fake stimulus set and a migrated
SQLite database per test."""

from tests.app.conftest import fake_set, sqlite_template, sqlite_url  # noqa: F401
