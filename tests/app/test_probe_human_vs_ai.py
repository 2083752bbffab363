"""Probe trials in human-vs-ai.csv: the observers read the run the participant pushed (its record),
not the stimulus's video episode; a probe answer whose record is gone refuses the comparison."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from app.probe.storage import load_record
from app.researcher.human_vs_ai import human_vs_ai_tables
from app.researcher.human_vs_ai_probe import pushed_slots
from app.security import pseudonym
from app.storage.models import Participant
from app.study.artifacts import scalable_lstm_probabilities
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from tests.app.probe_env import open_person, probe_env, probe_set, socket_url
from training.adversary.probing import ProbedEpisodes, push_response_scores


@pytest.fixture(scope="module")
def stimuli(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return probe_set(tmp_path_factory.mktemp("probe-hva") / "set")


def synced(env, stimuli: Path) -> StudyContext:  # noqa: ANN001
    """The study as `leaderid serve` syncs it: with the data folder (where the records are)."""
    with env.db.write() as s:
        study = StudyContext.from_row(sync_study(s, env.definition, load_stimulus_set(stimuli),
                                                 env.settings.data_dir))
    env.client.app.state.site.registry.forget()
    return study


def chase(person, trial: dict, robot: int | None, frames: int) -> dict:  # noqa: ANN001
    """Steer the probe at robot slot ``robot`` each frame (None: to a corner, away), stop after
    ``frames`` frames; the last message."""
    with person.client.websocket_connect(socket_url(person, trial), headers={"origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] == "start"
        seen = 0
        while True:
            msg = ws.receive_json()
            if msg["type"] == "frame":
                seen += 1
                x, y = msg["robots"][robot] if robot is not None else (0.95, -0.95)
                ws.send_json({"t": "target", "x": x, "y": y})
                if seen == frames:
                    ws.send_json({"t": "stop", "client_ms": 1.0})
            elif msg["type"] in ("stopped", "ended"):
                return msg


def test_probe_rows_read_the_pushed_run(tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        study = synced(env, stimuli)
        pushed, parked = open_person(env), open_person(env)
        for person, robot in ((pushed, 0), (parked, None)):
            for _ in range(2):  # the practice trial, then the first scored one
                trial = person.trial().json()["trial"]
                chase(person, trial, robot, 30)
                assert person.answer(trial["token"], trial["labels"][1]).status_code == 200
        with env.db.read() as s:
            table, seeds = human_vs_ai_tables(s, study, env.settings.secret())
        rows = table.dicts()
        with env.db.read() as s:  # the first to enter is the one who chased robot 1
            first = s.scalar(select(Participant.public_id).order_by(Participant.id).limit(1))
        chaser = pseudonym(env.settings.secret(), first)
        assert len(rows) == 4 and {r["mode"] for r in rows} == {"probe"}
        assert [r["phase"] for r in rows].count("scored") == 2
        records = {}
        for path in study.probe_dir.glob("*.npz"):
            record = load_record(path)
            records[(int(record["seed"]), int(record["leader_label"]))] = record
        assert len(records) == 4
        for row in rows:
            record = records[(row["stimulus_seed"], row["true_leader"])]
            touched = bool((pushed_slots(record["positions"], record["probe"]) >= 0).any())
            assert (row["ai_push_choice"] is not None) == touched
            if row["participant_id"] == chaser:
                assert touched  # steered into robot 1 for 3 s
            labels = [int(v) for v in record["labels"]]
            probs = scalable_lstm_probabilities(record["positions"])
            steps = len(record["positions"]) - 1
            assert row["ai_frames_at_stop"] == steps + 1
            assert row["watched_s"] == pytest.approx(0.1 * steps)
            assert row["true_leader"] == record["leader_label"]
            slot = int(np.argmax(probs[steps]))
            assert row["ai_choice_at_stop"] == row["ai_choice_full"] == labels[slot]
            assert row["ai_p_leader_full"] == pytest.approx(probs[steps, labels.index(row["true_leader"])])
            if row["ai_push_choice"] is None:
                assert row["ai_push_correct"] is None
                continue
            slots = pushed_slots(record["positions"], record["probe"])
            episodes = ProbedEpisodes(record["positions"][None].astype(np.float64), record["probe"][None],
                                      slots[None], np.zeros(1, np.int64))
            scores = push_response_scores(episodes)[0]
            candidates = np.unique(slots[slots >= 0])
            assert row["ai_push_choice"] == labels[candidates[np.argmax(scores[candidates])]]
            assert row["ai_push_correct"] == (row["ai_push_choice"] == row["true_leader"])
        # Every seed's observer reads the same records: the seed table counts both answers.
        assert sum(r["answers"] for r in seeds.dicts() if r["measure"] == "full") == 2


def test_a_lost_probe_record_refuses_the_comparison(tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        study = synced(env, stimuli)
        person = open_person(env)
        trial = person.trial().json()["trial"]
        chase(person, trial, 0, 8)
        assert person.answer(trial["token"], trial["labels"][0]).status_code == 200
        (record,) = study.probe_dir.glob("*.npz")
        record.unlink()
        with env.db.read() as s, pytest.raises(ValueError, match="probe trials have no record") as refused:
            human_vs_ai_tables(s, study, env.settings.secret())
        assert "trial 1 of participant" in str(refused.value)
