"""No cheating in probe trials: before the answer, nothing the page fetches and no message on the
probe's socket names the leader or the goal, the episode seed or the stimulus; the review replay
opens only after the answer."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from app.probe.storage import load_record, record_path
from tests.app.flow import Person
from tests.app.probe_env import probe_env, probe_set
from tests.app.test_reliability_leaks import LEADER_WORD, leaks, recorded_task, secrets_of


@pytest.fixture(scope="module")
def stimuli(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return probe_set(tmp_path_factory.mktemp("probe-leaks") / "set", seed=7)


def test_nothing_before_a_probe_answer_names_its_leader_or_goal(tmp_path: Path, sqlite_url: str,
                                                               stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        person = Person(env.client.app)
        recorder = recorded_task(person)
        answered: set[str] = set()
        while True:
            state = person.trial().json()
            if state["trial"] is None:
                break
            trial = state["trial"]
            secret = secrets_of(env, trial["token"])
            early = person.client.get(f"/study/test-study/api/trials/{trial['token']}/replay")
            assert early.status_code == 409
            messages = []
            with person.client.websocket_connect(trial["probe"]["socket"]) as ws:
                while len(messages) < 6:
                    messages.append(ws.receive_text())
                    ws.send_json({"t": "target", "x": 0.0, "y": -0.7})
                ws.send_json({"t": "stop"})
                while json.loads(messages[-1])["type"] != "stopped":
                    messages.append(ws.receive_text())
            found = leaks(recorder, secret, answered, env.study.media_dir)
            record = load_record(record_path(env.settings.data_dir, "test-study", trial["token"]))
            goal = [round(float(v), 4) for v in record["goal"]]
            seed = re.compile(rf"\b{secret['seed']}\b")
            for text in messages:
                assert not LEADER_WORD.search(text) and "goal" not in text.lower(), text
                assert not seed.search(text) and secret["key"] not in text
                assert json.dumps(goal, separators=(",", ":")) not in text
            assert not found, found
            response = person.answer(trial["token"], secret["leader"])
            assert response.status_code == 200
            answered.add(str(response.url))
            replay = person.client.get(response.json()["replay"])
            assert replay.status_code == 200 and replay.json()["leader"] == secret["leader"]
            answered.add(str(replay.url))
