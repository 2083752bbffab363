"""Bad input, generated: ``benchmarks/fuzz_api.py``, run as a user runs it, sends schemathesis
cases from the site's OpenAPI schema (positive and negative, every operation) plus arbitrary JSON,
bytes and form fields, in and out of a real participant's session; no 5xx, every rejection a 4xx
with a message (``tests/app/response_checks.py``, itself checked below)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.app.response_checks import check_response

ROOT = Path(__file__).resolve().parents[2]
CASES = 1500


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_fuzzed_requests_get_no_5xx_and_clear_4xx(tmp_path: Path) -> None:
    figures = tmp_path / "fuzz.json"
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "fuzz_api.py"), "--cases", str(CASES),
         "--seed", "1", "--json", str(figures)],
        cwd=ROOT, capture_output=True, text=True, timeout=590)
    print(done.stdout, done.stderr)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    report = json.loads(figures.read_text())
    statuses = {int(status): n for status, n in report["by_status"].items()}
    assert report["failures"] == []
    assert report["cases"] == CASES
    assert len(report["by_operation"]) >= 30      # every schema operation, both generation modes
    assert report["answers_stored"] > 0           # valid cases went all the way to the database
    assert statuses.get(422, 0) > 0 and statuses.get(200, 0) > 0
    assert not any(status >= 500 for status in statuses)


def test_checker_catches_a_server_error_and_a_bare_4xx() -> None:
    class R:
        def __init__(self, status: int, text: str, kind: str) -> None:
            self.status_code, self.text = status, text
            self.headers = {"content-type": kind}
            self.request = type("Q", (), {"method": "GET"})()

        def json(self) -> dict:
            return json.loads(self.text)

    assert check_response("/study/s/api/trial", R(500, '{"detail": "x"}', "application/json"))
    assert check_response("/study/s/api/trial", R(422, '{"detail": ""}', "application/json"))
    assert check_response("/study/s/api/trial", R(400, "oops", "text/plain"))
    assert check_response("/study/s/consent", R(403, "Forbidden", "text/plain"))
    assert check_response("/study/s/api/trial", R(404, '{"detail": "No such trial here."}',
                                                  "application/json")) is None
    assert check_response("/study/s/consent", R(403, "<h1>Sorry</h1><p>Expired.</p>",
                                                "text/html; charset=utf-8")) is None
