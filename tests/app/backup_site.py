"""The backup test's site and participants: a study whose stimulus set lives in the data folder (so
the archive carries it), the real ``leaderid serve`` in a subprocess, and participants that talk
to it over HTTP with ``tests.app.flow.Person``'s requests on an ``httpx.Client``, each in its own
thread, keeping a record of every answer the server acknowledged."""

from __future__ import annotations

import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person
from tests.app.study_env import write_study_file

__all__ = ["Ack", "Ledger", "RemotePerson", "write_site"]

SLUG = "backup-study"


def write_site(folder: Path, data_dir: Path, *, participants: int, trials: int) -> Path:
    """A two-condition fake set in ``data_dir/stimuli/<slug>`` (where a study file without
    ``stimuli`` keeps it) and the study file ``folder/study.toml``; returns the file."""
    write_fake_stimulus_set(data_dir / "stimuli" / SLUG, ("scripted_pd", "naive"), demos=1,
                            trials=trials, seconds=2.0, share_media=True)
    path = write_study_file(folder / "study.toml", data_dir, per_condition=participants,
                            name=f'"{SLUG}"', trials=trials)
    path.write_text("\n".join(line for line in path.read_text().splitlines()
                              if not line.startswith("stimuli =")) + "\n")
    return path


class RemotePerson(Person):
    """``Person`` over the network: the same requests, sent to a served site."""

    def __init__(self, base_url: str, slug: str = SLUG) -> None:
        self.client = httpx.Client(base_url=base_url, timeout=60)
        self.slug = slug
        self.base = f"/study/{slug}"
        self.csrf = None

    def move_to(self, base_url: str) -> None:
        """Go on at another address with the same cookies (the session) and CSRF token."""
        cookies = httpx.Cookies()
        for cookie in self.client.cookies.jar:
            cookies.set(cookie.name, cookie.value)
        self.client.close()
        self.client = httpx.Client(base_url=base_url, timeout=60, cookies=cookies)


@dataclass(frozen=True)
class Ack:
    person: int
    token: str
    key: str
    choice: int
    confidence: int


@dataclass
class Ledger:
    """What the participants sent and what the server acknowledged, shared by their threads."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    acks: list[Ack] = field(default_factory=list)
    sent: set[str] = field(default_factory=set)
    errors: list[str] = field(default_factory=list)

    def acknowledged(self) -> list[Ack]:
        with self.lock:
            return list(self.acks)

    def per_person(self, people: int) -> list[int]:
        with self.lock:
            counts = [0] * people
            for ack in self.acks:
                counts[ack.person] += 1
            return counts


def answer_trials(number: int, person: RemotePerson, ledger: Ledger, stop: threading.Event,
                  think_s: float, at_most: int | None = None) -> int:
    """Answer trials until none is left, ``stop`` is set or ``at_most`` were answered here;
    returns how many."""
    done = 0
    while not stop.is_set() and (at_most is None or done < at_most):
        state = person.trial()
        if state.status_code != 200:
            ledger.errors.append(f"participant {number}: trial {state.status_code} {state.text[:200]}")
            return done
        trial = state.json()["trial"]
        if trial is None:
            return done
        token = trial["token"]
        stopped = person.stop(token)
        if stopped.status_code != 200:
            ledger.errors.append(f"participant {number}: stop {stopped.status_code} {stopped.text[:200]}")
            return done
        key, choice, confidence = secrets.token_hex(8), 1 + (number + done) % 6, 50 + done % 50
        with ledger.lock:
            ledger.sent.add(token)
        answered = person.answer(token, choice, confidence=confidence, key=key)
        if answered.status_code != 200:
            ledger.errors.append(f"participant {number}: answer {answered.status_code} "
                                 f"{answered.text[:200]}")
            return done
        with ledger.lock:
            ledger.acks.append(Ack(number, token, key, choice, confidence))
        done += 1
        time.sleep(think_s)
    return done
