"""Under CI (``CI=true``) or ``LEADERID_REQUIRE_ALL=1`` no test may pass by skipping: every skip,
whatever raised it (``pytest.skip``, ``importorskip``, a ``skipif`` mark), is reported as a
failure with its reason. The tests that need PostgreSQL, Chromium, Redis or ruff already fail
through ``tests.app.needs.missing``; this catches any other way a test could go quiet."""

from __future__ import annotations

import pytest

from tests.app.needs import require_all


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):  # noqa: ANN201
    outcome = yield
    report = outcome.get_result()
    if report.skipped and require_all() and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = (f"skipped under CI=true / LEADERID_REQUIRE_ALL=1, which counts as a "
                           f"failure: {reason}")
