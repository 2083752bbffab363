"""Fuzz the study site from its OpenAPI schema: thousands of generated requests, no 5xx, every
rejection a 4xx with a message.

Cases come from schemathesis (positive and negative generation from ``/openapi.json``, every
operation), plus hypothesis strategies the schema cannot describe: arbitrary JSON and raw bytes as
an answer body, arbitrary form fields on every form. Each case is sent in one of three ways, so the
fuzzing reaches past the first check: as generated (no session), in a real participant's session
with the study's slug (and, mostly, a valid CSRF header), or in that session aimed at the
participant's current trial; researcher routes also with a signed-in researcher. A participant who
finishes, withdraws or declines is replaced by a new one.

Checked for every response (``tests/app/response_checks.py``): status < 500; a 4xx carries a
message (JSON ``{"detail": "…"}`` with a non-empty text for the API, media and researcher
downloads; a page with a heading and text for people), and never a traceback.

    python benchmarks/fuzz_api.py                 # 5000 cases, prints the figures
    python benchmarks/fuzz_api.py --cases 20000 --seed 3 --json fuzz.json

``tests/app/test_reliability_fuzz.py`` runs it in CI with fewer cases.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.app.researcher_client import signed_in  # noqa: E402
from tests.app.response_checks import check_response  # noqa: E402

__all__ = ["FuzzReport", "fuzz_app", "fuzz_fresh_site"]

FORM_KEYS = ("csrf_token", "start_token", "form_token", "decision", "consent_version", "q_stop",
             "a_differences", "token")


@dataclass
class FuzzReport:
    cases: int = 0
    by_operation: Counter = field(default_factory=Counter)
    by_status: Counter = field(default_factory=Counter)
    by_mode: Counter = field(default_factory=Counter)
    answers_stored: int = 0
    participants_used: int = 0
    failures: list[str] = field(default_factory=list)
    seconds: float = 0.0
    request_seconds: float = 0.0

    @property
    def failed(self) -> int:
        return len(self.failures)

    def line(self) -> str:
        statuses = ", ".join(f"{k}: {v}" for k, v in sorted(self.by_status.items()))
        return (f"fuzz: {self.cases} cases over {len(self.by_operation)} operations "
                f"({', '.join(f'{k} {v}' for k, v in sorted(self.by_mode.items()))}), "
                f"{self.failed} failures; statuses {statuses}; answers stored by valid cases "
                f"{self.answers_stored}, participants {self.participants_used}; "
                f"{self.seconds:.1f} s ({self.request_seconds:.1f} s in requests)")


class FuzzSite:
    """The app, a signed-in researcher, and the participant whose session the cases borrow."""

    def __init__(self, app: Any, slug: str, researcher_token: str) -> None:
        from fastapi.testclient import TestClient

        self.app = app
        self.slug = slug
        self.person: Any = None
        self.token: str | None = None
        self.dirty = True
        self.participants = 0
        self.raw = TestClient(app, raise_server_exceptions=False)
        self.researcher = signed_in(app, researcher_token)

    def new_person(self) -> None:
        from tests.app.flow import Person

        self.person = Person(self.app, self.slug)
        self.person.begin()
        self.participants += 1
        self.dirty = True

    def current_token(self) -> str:
        if self.person is None:
            self.new_person()
        if self.dirty:
            for _ in range(3):
                response = self.person.trial()
                trial = response.json().get("trial") if response.status_code == 200 else None
                if trial is not None:
                    self.token = trial["token"]
                    break
                self.new_person()
            self.dirty = False
        return self.token or "0" * 16


def _strategies(schema: Any) -> dict[str, Any]:
    from schemathesis import GenerationMode

    found: dict[str, Any] = {}
    for result in schema.get_all_operations():
        operation = result.ok()
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            try:
                found[f"{operation.label} [{mode.value}]"] = operation.as_strategy(mode)
            except Exception as exc:  # noqa: BLE001 - an operation schemathesis cannot negate
                warnings.warn(f"{operation.label} {mode.value}: {exc}", stacklevel=1)
    return found


def _json_values() -> Any:
    from hypothesis import strategies as st

    scalars = (st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True)
               | st.text(max_size=40))
    return st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                        | st.dictionaries(st.text(max_size=12), inner, max_size=5), max_leaves=12)


def fuzz_app(app: Any, slug: str, researcher_token: str, cases: int, seed: int = 0) -> FuzzReport:
    """Run ``cases`` generated requests against ``app`` (in-process); see the module docstring."""
    import schemathesis
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hyp_seed
    from hypothesis import strategies as st

    site = FuzzSite(app, slug, researcher_token)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spec = site.raw.get("/openapi.json").json()
        schema = schemathesis.openapi.from_dict(spec)
        strategies = _strategies(schema)
    labels = sorted(strategies)
    report = FuzzReport()
    answer_path = f"/study/{slug}/api/trials/{{}}/answer"
    form_paths = [p for p, ops in spec["paths"].items() if "post" in ops
                  and "/api/" not in p and "requestBody" not in ops["post"]]

    def send(client: Any, method: str, url: str, **kw: Any) -> Any:
        started = time.perf_counter()
        response = client.request(method, url, follow_redirects=False, **kw)
        report.request_seconds += time.perf_counter() - started
        return response

    def record(label: str, mode: str, path: str, response: Any, what: str) -> None:
        report.cases += 1
        report.by_operation[label] += 1
        report.by_mode[mode] += 1
        report.by_status[response.status_code] += 1
        problem = check_response(path, response)
        if problem and len(report.failures) < 100:
            report.failures.append(f"{label} ({mode}) {what}: {problem}")

    @settings(max_examples=cases, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck), phases=[Phase.generate])
    @given(st.data())
    @hyp_seed(seed)
    def one(data: Any) -> None:
        kind = data.draw(st.sampled_from(["schema"] * 7 + ["json-body", "raw-body", "form",
                                                           "near-valid answer"]))
        mode = data.draw(st.sampled_from(["as generated", "session", "session+trial"]))
        csrf_ok = data.draw(st.integers(0, 9)) < 8
        if mode == "as generated":
            client = site.raw
        else:
            if site.person is None:
                site.new_person()
            client = site.person.client
        headers = {"X-CSRF-Token": site.person.csrf} if (mode != "as generated" and csrf_ok) else {}
        if kind == "json-body":
            token = site.current_token() if mode == "session+trial" else quote(data.draw(
                st.text(min_size=1, max_size=20).filter(lambda t: t not in (".", ".."))), safe="")
            client = site.person.client if mode != "as generated" else site.raw
            body = data.draw(_json_values())
            path = answer_path.format(token)
            response = send(client, "POST", path, content=json.dumps(body).encode(),
                            headers={**headers, "Content-Type": "application/json"})
            record("POST answer (any JSON)", mode, path, response, repr(body)[:120])
        elif kind == "near-valid answer":
            # Mostly valid answers to the participant's real trial (stored, scored, refused as a
            # second answer...), with one field at a time pushed to an edge.
            token = site.current_token() if mode != "as generated" else "0" * 16
            body = data.draw(st.fixed_dictionaries({
                "idempotency_key": st.from_regex(r"\A[A-Za-z0-9_-]{8,64}\Z"),
                "choice": st.integers(1, 6), "confidence": st.integers(0, 100),
                "video_time": st.none() | st.floats(0, 2.4),
            }, optional={"replays": st.integers(0, 5), "space_ms": st.floats(0, 1e6),
                         "click_ms": st.floats(0, 1e6) | st.none()}))
            edge = data.draw(st.sampled_from([None, None, "idempotency_key", "choice",
                                              "confidence", "video_time", "replays", "loaded_ms",
                                              "unknown_field"]))
            if edge is not None:
                body[edge] = data.draw(st.integers(-3, 1003) | st.floats() | _json_values())
            path = answer_path.format(token)
            stop = data.draw(st.booleans())
            if stop:
                send(client, "POST", f"/study/{slug}/api/trials/{token}/stop", headers=headers,
                     json={"video_time": 0.5})
            response = send(client, "POST", path, content=json.dumps(body).encode(),
                            headers={**headers, "Content-Type": "application/json"})
            record("POST answer (near-valid)", mode, path, response, repr(body)[:120])
            if response.status_code == 200:
                report.answers_stored += int(not response.json()["replayed"])
                site.dirty = True
        elif kind == "raw-body":
            token = site.current_token() if mode != "as generated" else "0" * 16
            content = data.draw(st.binary(max_size=300))
            kind_header = data.draw(st.sampled_from(["application/json", "text/plain",
                                                     "application/x-www-form-urlencoded", ""]))
            path = answer_path.format(token)
            response = send(client, "POST", path, content=content,
                            headers={**headers, "Content-Type": kind_header})
            record("POST answer (raw bytes)", mode, path, response, repr(content)[:120])
        elif kind == "form":
            path = data.draw(st.sampled_from(form_paths)).replace("{slug}", slug)
            fields = data.draw(st.dictionaries(
                st.sampled_from(FORM_KEYS) | st.text(max_size=10), st.text(max_size=60), max_size=6))
            if mode != "as generated" and csrf_ok and site.person.csrf:
                fields.setdefault("csrf_token", site.person.csrf)
            response = send(client, "POST", path, data=fields)
            record(f"POST {path} (any form)", mode, path, response, repr(fields)[:120])
            if response.status_code < 400:
                site.dirty = True
        else:
            label = data.draw(st.sampled_from(labels))
            case = data.draw(strategies[label])
            params = case.path_parameters or {}
            if mode != "as generated" and "slug" in params:
                params["slug"] = slug
            if mode == "session+trial" and "trial_token" in params:
                params["trial_token"] = site.current_token()
            if case.path.startswith("/researcher") and mode != "as generated":
                client = site.researcher
            if case.headers and "x-csrf-token" in case.headers and headers:
                case.headers["x-csrf-token"] = headers["X-CSRF-Token"]
            kwargs = case.as_transport_kwargs(base_url="http://testserver")
            kwargs.pop("cookies", None)
            extra_headers = kwargs.pop("headers", {}) or {}
            if headers and "x-csrf-token" not in {k.lower() for k in extra_headers}:
                extra_headers.update(headers)
            method, url = kwargs.pop("method"), kwargs.pop("url")
            if "name" in params and "export" in case.path and str(params["name"]).startswith(
                    "human-vs-ai"):
                return  # would load the bundled observer network: not what this fuzzes
            response = send(client, method, url, headers=extra_headers, **kwargs)
            path = url.removeprefix("http://testserver")
            record(label, mode, path, response, f"{method} {path[:100]}")
            if response.status_code < 400 and method == "POST":
                site.dirty = True
                if "/answer" in path and response.status_code == 200:
                    report.answers_stored += int(not response.json()["replayed"])

    started = time.perf_counter()
    one()
    report.seconds = time.perf_counter() - started
    report.participants_used = site.participants
    return report


def fuzz_fresh_site(folder: Path, cases: int, seed: int = 0) -> FuzzReport:
    """A throw-away SQLite site with the tiny test stimulus set, fuzzed with ``cases`` requests."""
    from app.storage.migrate import upgrade
    from app.web.limits import RateLimiter
    from tests.app.fakeset import write_fake_stimulus_set
    from tests.app.study_env import build_env

    folder.mkdir(parents=True, exist_ok=True)
    stimuli = folder / "set"
    write_fake_stimulus_set(stimuli, ("scripted_pd", "naive"), demos=1, trials=2, seconds=2.0)
    url = f"sqlite:///{folder / 'db.sqlite3'}"
    upgrade(url)
    env = build_env(folder, url, stimuli, per_condition=100_000)
    env.client.app.state.site.entry_limiter = RateLimiter(0, 1)  # its participants share one address
    try:
        with env.client:
            return fuzz_app(env.client.app, env.definition.name,
                            env.settings.researcher_secret(), cases, seed)
    finally:
        env.db.dispose()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args(argv)
    folder = Path(tempfile.mkdtemp(prefix="leaderid-fuzz-"))
    try:
        report = fuzz_fresh_site(folder, args.cases, args.seed)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(report.line())
    for label, n in sorted(report.by_operation.items()):
        print(f"  {n:6d}  {label}")
    for failure in report.failures[:30]:
        print("  FAILURE:", failure)
    if args.json:
        args.json.write_text(json.dumps({**vars(report), "failed": report.failed}, indent=2))
    return 1 if report.failures else 0


if __name__ == "__main__":
    sys.exit(main())
