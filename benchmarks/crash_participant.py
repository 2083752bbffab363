"""The crash test's simulated participants: the task page's requests over HTTP, retried as the page
retries them through an outage, and the acknowledgements the server gave (``crash_test.py``)."""

from __future__ import annotations

import asyncio
import random
import re
import secrets
import time
import uuid
from dataclasses import dataclass, field

import httpx

__all__ = ["SLUG", "Ack", "CrashResult", "GaveUp", "Harness", "SimParticipant"]

CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
CODE = re.compile(r'id="completion-code">([^<]+)<')
SLUG = "crash"
RETRY_DEADLINE_S = 120.0   # a participant gives up on a request after this long (the page never does)


@dataclass
class CrashResult:
    """The figures of one run and the problems it found (none: every check passed)."""

    backend: str
    participants: int
    expected_answers: int
    kills: int = 0
    acknowledged: int = 0
    acknowledged_before_kills: list[int] = field(default_factory=list)
    missing_after_kill: int = 0
    stored: int = 0
    stored_distinct_trials: int = 0
    replayed: int = 0              # answer retries the server recognised (stored before the kill)
    in_flight_at_kills: int = 0    # answer requests sent but not yet acknowledged at a kill
    completed: int = 0
    codes_matching: int = 0
    outage_errors: int = 0         # connection errors and 502/503 seen by participants (retried)
    requests: int = 0
    stages_at_kills: list[dict[str, int]] = field(default_factory=list)
    downtime_s: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def line(self) -> str:
        return (f"[{self.backend}] participants {self.participants}, completed {self.completed}, "
                f"codes matching the database {self.codes_matching}; kills survived {self.kills} "
                f"(down {', '.join(f'{d:.1f}' for d in self.downtime_s)} s); answers acknowledged "
                f"{self.acknowledged} / stored {self.stored} (distinct trials "
                f"{self.stored_distinct_trials}) / expected {self.expected_answers}; acknowledged "
                f"before each kill {self.acknowledged_before_kills}, missing after a kill "
                f"{self.missing_after_kill}; in flight at the kills {self.in_flight_at_kills}, "
                f"recognised retries {self.replayed}; outage errors retried {self.outage_errors}; "
                f"requests {self.requests}; wall {self.wall_s:.1f} s; "
                f"{'OK' if self.ok else 'PROBLEMS: ' + str(len(self.problems))}")


class GaveUp(RuntimeError):
    """A request that kept failing for ``RETRY_DEADLINE_S``."""


@dataclass
class Ack:
    """What a participant sent in an answer the server acknowledged."""

    key: str
    choice: int
    confidence: int
    position: int


class Harness:
    """Shared state of one run: the acknowledgements, the stages, the outage counters."""

    def __init__(self, result: CrashResult) -> None:
        self.result = result
        self.acked: dict[str, Ack] = {}          # trial token -> what the participant sent
        self.in_flight: set[str] = set()         # trial tokens with an answer request outstanding
        self.stage: dict[int, str] = {}
        self.codes: dict[str, str] = {}          # worker id -> code shown on the done page

    def problem(self, text: str) -> None:
        if len(self.result.problems) < 200:
            self.result.problems.append(text)


class SimParticipant:
    """One MTurk worker from the entry link to the completion code, as ``static/task.js`` goes."""

    def __init__(self, number: int, base: str, harness: Harness, think: float,
                 rng: random.Random) -> None:
        self.number = number
        self.root = base
        self.base = f"{base}/study/{SLUG}"
        self.h = harness
        self.think = think
        self.rng = rng
        self.worker = f"W{number:05d}{secrets.token_hex(4).upper()}"
        self.assignment = "A" + secrets.token_hex(8).upper()
        self.client = httpx.AsyncClient(timeout=20, limits=httpx.Limits(max_connections=2))
        self.csrf = ""
        self.answered = 0

    async def call(self, method: str, url: str, **kw) -> httpx.Response:  # noqa: ANN003
        """One request, retried like the page does until the server gives a non-5xx answer."""
        delay = 0.1
        deadline = time.monotonic() + RETRY_DEADLINE_S
        while True:
            self.h.result.requests += 1
            try:
                response = await self.client.request(method, url, **kw)
            except httpx.TransportError:
                self.h.result.outage_errors += 1
            else:
                if response.status_code < 500:
                    return response
                if response.status_code in (502, 503):
                    self.h.result.outage_errors += 1
                else:
                    self.h.problem(f"{method} {url}: {response.status_code} {response.text[:200]}")
            if time.monotonic() > deadline:
                raise GaveUp(f"participant {self.number}: {method} {url} failed for "
                             f"{RETRY_DEADLINE_S:.0f} s")
            await asyncio.sleep(delay * self.rng.uniform(0.7, 1.3))
            delay = min(delay * 2, 1.0)

    async def page(self, url: str) -> tuple[str, str]:
        """GET (following redirects); returns the final path and the text, remembers the CSRF."""
        response = await self.call("GET", url, follow_redirects=True)
        found = CSRF.search(response.text)
        if found:
            self.csrf = found.group(1)
        if response.status_code != 200:
            self.h.problem(f"participant {self.number}: GET {url} -> {response.status_code} "
                           f"{response.text[:200]}")
        return response.url.path, response.text

    async def form(self, path: str, data: dict[str, str]) -> None:
        response = await self.call("POST", self.base + path,
                                   data={"csrf_token": self.csrf, **data})
        if response.status_code not in (200, 303):
            self.h.problem(f"participant {self.number}: POST {path} -> {response.status_code} "
                           f"{response.text[:200]}")

    async def pause(self, mean: float) -> None:
        await asyncio.sleep(self.rng.uniform(0.5, 1.5) * mean)

    async def trials(self) -> None:
        while True:
            response = await self.call("GET", self.base + "/api/trial")
            if response.status_code != 200:
                self.h.problem(f"participant {self.number}: /api/trial -> {response.status_code}")
                return
            state = response.json()
            trial = state["trial"]
            if trial is None:
                if self.answered != state["total"]:
                    self.h.problem(f"participant {self.number}: no trial left after "
                                   f"{self.answered} of {state['total']} answers")
                return
            token = trial["token"]
            if trial["position"] != self.answered or token in self.h.acked:
                self.h.problem(f"participant {self.number}: issued position {trial['position']} "
                               f"after {self.answered} acknowledged answers")
            if state["answered"] != self.answered:
                self.h.problem(f"participant {self.number}: server counts {state['answered']} "
                               f"answers, {self.answered} were acknowledged")
            video = await self.call("GET", self.root + trial["video"]["webm"],
                                    headers={"Range": "bytes=0-1023"})
            if video.status_code != 206:
                self.h.problem(f"participant {self.number}: question video -> {video.status_code}")
            await self.pause(self.think * 0.5)
            if not trial["stopped"]:
                video_time = round(self.rng.uniform(0.1, 1.9), 3)
                stop = await self.call("POST", f"{self.base}/api/trials/{token}/stop",
                                       json={"video_time": video_time, "client_ms": 1000.0},
                                       headers={"X-CSRF-Token": self.csrf})
                if stop.status_code != 200:
                    self.h.problem(f"participant {self.number}: stop -> {stop.status_code} "
                                   f"{stop.text[:200]}")
            else:
                video_time = trial["stop_video_time"]
            await self.pause(self.think * 0.4)
            ack = Ack(key=uuid.uuid4().hex, choice=self.rng.choice(trial["labels"]),
                      confidence=self.rng.randint(0, 100), position=trial["position"])
            body = {"idempotency_key": ack.key, "choice": ack.choice, "confidence": ack.confidence,
                    "video_time": video_time, "space_ms": 1000.0, "click_ms": 1500.0,
                    "submit_ms": 2000.0}
            self.h.in_flight.add(token)
            try:
                answer = await self.call("POST", f"{self.base}/api/trials/{token}/answer",
                                         json=body, headers={"X-CSRF-Token": self.csrf})
            finally:
                self.h.in_flight.discard(token)
            if answer.status_code != 200:
                self.h.problem(f"participant {self.number}: answer -> {answer.status_code} "
                               f"{answer.text[:200]}")
                return
            data = answer.json()
            if data["choice"] != ack.choice or data["confidence"] != ack.confidence:
                self.h.problem(f"participant {self.number}: the server acknowledged another answer")
            self.h.acked[token] = ack
            self.h.result.acknowledged += 1
            self.h.result.replayed += int(data["replayed"])
            self.answered += 1
            await self.pause(self.think * 0.1)

    async def run(self) -> None:
        """Entry, then whatever step the server says the participant is at, until the end."""
        self.h.stage[self.number] = "entry"
        query = (f"?assignmentId={self.assignment}&hitId=CRASH&workerId={self.worker}"
                 f"&turkSubmitTo=https://workersandbox.mturk.com")
        async with self.client:
            path, text = await self.page(self.base + query)
            for _ in range(50):
                step = path.rsplit("/", 1)[-1]
                self.h.stage[self.number] = step
                if step == "consent":
                    await self.form("/consent", {"consent_version": "v1", "decision": "agree"})
                elif step == "instructions":
                    await self.form("/instructions", {"q_stop": "0"})
                elif step == "task":
                    await self.trials()
                elif step == "questionnaire":
                    await self.pause(self.think)
                    await self.form("/questionnaire", {"a_differences": f"crash test {self.number}"})
                elif step == "done":
                    found = CODE.search(text)
                    if found is None:
                        self.h.problem(f"participant {self.number}: no completion code shown")
                    else:
                        self.h.codes[self.worker] = found.group(1).strip()
                    return
                else:
                    self.h.problem(f"participant {self.number}: unexpected page {path}")
                    return
                path, text = await self.page(self.base + "/next")
            self.h.problem(f"participant {self.number}: did not reach the end")
