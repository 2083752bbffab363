"""What a test does when something it needs is not on this machine: skip it on a developer's
machine, but fail it under CI (``CI=true``), where a missing PostgreSQL or Chromium means the run
proves less than it claims."""

from __future__ import annotations

import os

import pytest

__all__ = ["in_ci", "missing"]


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("true", "1", "yes")


def missing(reason: str) -> None:
    """Skip (or, under CI, fail) the running test because ``reason``."""
    if in_ci():
        pytest.fail(f"{reason} (CI=true: a missing dependency fails the run instead of skipping)",
                    pytrace=False)
    pytest.skip(reason)
