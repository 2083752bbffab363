"""A probe study for the tests: a fake stimulus set's episodes run live (``mode = "probe"``)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person
from tests.app.study_env import Env, build_env

__all__ = ["probe_env", "probe_set", "open_person", "play_probe"]

FAST_HZ = 25.0  # wall-clock steps a second in the tests (the physics' dt stays 0.1 s)


def probe_set(root: Path, seed: int = 0) -> Path:
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=2, seconds=5.0, seed=seed)
    return root


@contextmanager
def probe_env(tmp: Path, url: str, stimuli: Path, rate_hz: float = FAST_HZ, **overrides: Any) -> Iterator[Env]:
    overrides.setdefault("mode", '"probe"')
    built = build_env(tmp, url, stimuli, **overrides)
    built.client.app.state.probe.rate_hz = rate_hz
    with built.client:
        yield built
    built.db.dispose()


def open_person(env: Env) -> Person:
    person = Person(env.client.app)
    person.begin()
    return person


def socket_url(person: Person, trial: dict) -> str:
    return trial["probe"]["socket"]


def play_probe(person: Person, trial: dict, targets: list[tuple[float, float]], stop_after: int | None):
    """Connect, send ``targets`` one per frame, stop after ``stop_after`` frames (None: let it end);
    returns (start message, frames received, last message)."""
    frames = []
    with person.client.websocket_connect(socket_url(person, trial),
                                         headers={"origin": "http://testserver"}) as ws:
        start = ws.receive_json()
        assert start["type"] == "start", start
        i = 0
        while True:
            msg = ws.receive_json()
            if msg["type"] == "frame":
                frames.append(msg)
                x, y = targets[min(i, len(targets) - 1)]
                ws.send_json({"t": "target", "x": x, "y": y})
                i += 1
                if stop_after is not None and len(frames) >= stop_after:
                    ws.send_json({"t": "stop", "client_ms": 1234.0})
            elif msg["type"] in ("stopped", "ended"):
                return start, frames, msg
