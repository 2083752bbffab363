"""Bad input, generated: ``benchmarks/fuzz_api.py`` sends schemathesis cases from the site's OpenAPI
schema (positive and negative, every operation) plus arbitrary JSON, bytes and form fields, in and
out of a real participant's session; no 5xx, every rejection a 4xx with a message."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.fuzz_api import check_response, fuzz_fresh_site

CASES = 1500


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_fuzzed_requests_get_no_5xx_and_clear_4xx(tmp_path: Path) -> None:
    report = fuzz_fresh_site(tmp_path, CASES, seed=1)
    print(report.line())
    assert report.failures == []
    assert report.cases == CASES
    assert len(report.by_operation) >= 30          # every schema operation, both generation modes
    assert report.answers_stored > 0               # valid cases went all the way to the database
    assert report.by_status[422] > 0 and report.by_status[200] > 0
    assert not any(status >= 500 for status in report.by_status)


def test_checker_catches_a_server_error_and_a_bare_4xx() -> None:
    class R:
        def __init__(self, status: int, text: str, kind: str) -> None:
            self.status_code, self.text = status, text
            self.headers = {"content-type": kind}
            self.request = type("Q", (), {"method": "GET"})()

        def json(self) -> dict:
            import json

            return json.loads(self.text)

    assert check_response("/study/s/api/trial", R(500, '{"detail": "x"}', "application/json"))
    assert check_response("/study/s/api/trial", R(422, '{"detail": ""}', "application/json"))
    assert check_response("/study/s/api/trial", R(400, "oops", "text/plain"))
    assert check_response("/study/s/consent", R(403, "Forbidden", "text/plain"))
    assert check_response("/study/s/api/trial", R(404, '{"detail": "No such trial here."}',
                                                  "application/json")) is None
    assert check_response("/study/s/consent", R(403, "<h1>Sorry</h1><p>Expired.</p>",
                                                "text/html; charset=utf-8")) is None
