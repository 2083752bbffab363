"""Helpers of the researcher-side tests: the test study with room for ten participants per
condition (``roomy``), and simulated participants who play it."""

from __future__ import annotations

import random
from contextlib import AbstractContextManager
from datetime import timedelta
from pathlib import Path

from sqlalchemy import func, select, update

from app.storage.models import Participant, utcnow
from tests.app.flow import Person
from tests.app.study_env import Env, running_env

FORMULA = "=HYPERLINK(\"http://x\",\"y\")"
WORKER = "WORKERSECRET42"


def roomy(tmp: Path, url: str, stimuli: Path, per_condition: int = 10,
          **overrides: object) -> AbstractContextManager[Env]:
    """The test study with room for ``per_condition`` participants per condition, running for the
    block (each test module wraps this in its ``roomy_env`` fixture)."""
    return running_env(tmp, url, stimuli, per_condition=per_condition, **overrides)


def play(person: Person, rng: random.Random, n: int | None = None) -> int:
    """Answer up to ``n`` trials with varied choices, confidences and stop times."""
    done = 0
    while n is None or done < n:
        state = person.trial().json()
        if state["trial"] is None:
            return done
        trial = state["trial"]
        stop_at = rng.choice([0.2, 0.7, 1.3, 1.9])
        assert person.stop(trial["token"], stop_at).status_code == 200
        response = person.answer(trial["token"], rng.choice(trial["labels"]), rng.randint(0, 100),
                                 video_time=stop_at, replays=rng.randint(0, 2))
        assert response.status_code == 200, response.text
        done += 1
    return done


def simulate(env: Env, seed: int = 7, completed: int = 6) -> dict[str, Person]:
    """``completed`` finish (the first one from MTurk), one in progress, one abandoned, one
    withdrawn, one entered without consenting."""
    app = env.client.app
    rng = random.Random(seed)
    people: dict[str, Person] = {}
    for i in range(completed):
        p = Person(app)
        if i == 0:  # an MTurk worker: the worker id must never reach an export
            assert p.enter_mturk(worker=WORKER).status_code == 303
            assert p.consent().status_code == 303
            assert p.pass_check().status_code == 303
            p.page_csrf("/task")
        else:
            p.begin()
        play(p, rng)
        text = FORMULA if i == 1 else ("@SUM(A1)" if i == 2 else f"leader moved first {i}")
        assert p.questionnaire(text).status_code == 303
        people[f"done{i}"] = p
    for name, answers in (("busy", 2), ("gone", 1), ("withdrawn", 1)):
        p = Person(app)
        p.begin()
        play(p, rng, answers)
        people[name] = p
    quitter = people["withdrawn"]
    csrf = quitter.page_csrf("/withdraw")
    assert quitter.post_form("/withdraw", {"csrf_token": csrf}).status_code == 303
    waiting = Person(app)
    waiting.start_direct()
    people["waiting"] = waiting
    # "gone" was last seen two hours ago: abandoned.
    with env.db.write() as session:
        gone = session.scalar(select(func.max(Participant.id)).where(
            Participant.status == "in_progress"))
        session.execute(update(Participant).where(Participant.id == gone)
                        .values(last_seen_at=utcnow() - timedelta(hours=2)))
    return people
