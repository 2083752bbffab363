"""Probe trials end to end over the WebSocket (TestClient): the run, the stop and its score, the
stored record and its exact re-simulation, pauses, and bad input closing the socket."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from app.probe.storage import load_record, record_path, summary
from app.storage.models import Answer, Trial
from sim.probe import resimulate
from sim.scenario import LeaderFollowerConfig
from tests.app.probe_env import open_person, play_probe, probe_env, probe_set
from training.controllers import load_controller


@pytest.fixture(scope="module")
def stimuli(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return probe_set(tmp_path_factory.mktemp("probe") / "set")


def _leader(env, token: str) -> int:  # noqa: ANN001
    with env.db.read() as s:
        return s.scalar(select(Trial).where(Trial.token == token)).stimulus.leader_label


def test_a_probe_trial_runs_stops_scores_and_replays(tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        person = open_person(env)
        trial = person.trial().json()["trial"]
        assert trial["mode"] == "probe" and trial["probe"]["socket"].endswith("/probe")
        start, frames, last = play_probe(person, trial, [(0.0, -0.6)] * 5 + [(0.3, -0.9)], stop_after=4)
        assert start["step"] == 0 and start["steps"] == 50 and start["labels"] == trial["labels"]
        assert "leader" not in start and "goal" not in start
        assert last["type"] == "stopped" and last["points_if_right"] > 0
        stopped_step = last["step"]
        assert stopped_step >= 4
        leader = _leader(env, trial["token"])
        answer = person.answer(trial["token"], leader, video_time=0.0)  # the client's time is ignored
        assert answer.status_code == 200, answer.text
        data = answer.json()
        assert data["correct"] and data["score"] == last["points_if_right"]
        assert data["replay"] and not data["review"]["mp4"]
        with env.db.read() as s:
            stored = s.scalars(select(Answer)).one()
            assert stored.reported_video_time == pytest.approx(stopped_step * 0.1)
        replay = person.client.get(data["replay"]).json()
        assert replay["leader"] == leader and len(replay["goal"]) == 2
        assert len(replay["robots"]) == stopped_step + 1 == len(replay["probe"])

        record = load_record(record_path(env.settings.data_dir, "test-study", trial["token"]))
        assert record["state"] == "stopped" and record["stopped_step"] == stopped_step
        # The probe moved towards its targets and never jumped.
        steps = np.linalg.norm(np.diff(record["probe"], axis=0), axis=-1)
        assert steps.max() <= 3.0 * 0.1 + 1e-6 and steps.sum() > 0.1
        # Re-simulated alone from the stored targets: the same trajectory, bit for bit.
        cfg = LeaderFollowerConfig(n_agents=6, goal_at_top=True)
        frames_again, actions_again, _ = resimulate(load_controller(record["algorithm"]), cfg, record["seed"],
                                                    torch.from_numpy(record["targets"]))
        order = record["order"]
        assert np.array_equal(frames_again.numpy()[:, order], record["positions"])
        assert np.array_equal(frames_again.numpy()[:, -1], record["probe"])
        assert np.array_equal(actions_again.numpy()[:, order], record["actions"])
        assert summary(record)["probe_path_length"] > 0.1


def test_a_dropped_connection_pauses_and_a_new_one_resumes_at_the_same_step(
        tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        person = open_person(env)
        trial = person.trial().json()["trial"]
        url = trial["probe"]["socket"]
        with person.client.websocket_connect(url) as ws:
            ws.receive_json()
            for _ in range(4):
                assert ws.receive_json()["type"] == "frame"
        path = record_path(env.settings.data_dir, "test-study", trial["token"])
        for _ in range(100):  # the handler saves the pause as it sees the close
            record = load_record(path)
            if record is not None and record["pauses"]:
                break
            import time
            time.sleep(0.02)
        paused_at = record["pauses"][0]["step"]
        assert record["state"] == "paused" and paused_at >= 4
        # A fresh process's loop (nothing in memory) picks the trial up from the record.
        env.client.app.state.probe.engine.runs.clear()
        with person.client.websocket_connect(url) as ws:
            start = ws.receive_json()
            assert start["step"] == paused_at
            assert np.allclose(start["probe"], record["probe"][-1], atol=1e-4)
            assert ws.receive_json()["step"] == paused_at + 1
        again = load_record(path)
        assert len(again["pauses"]) == 2 and again["pauses"][0]["resumed_at"]


@pytest.mark.parametrize(("send", "code"), [
    ("x" * 300, 1009), ("not json", 4400), ('{"t": "warp", "x": 1}', 4400),
    ('{"t": "target", "x": "a", "y": 0}', 4400), ('{"t": "target", "x": 1e999, "y": 0}', 4400),
])
def test_bad_messages_close_the_socket_with_a_code(tmp_path: Path, sqlite_url: str, stimuli: Path,
                                                   send: str, code: int) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        person = open_person(env)
        trial = person.trial().json()["trial"]
        with person.client.websocket_connect(trial["probe"]["socket"]) as ws:
            ws.receive_json()
            ws.send_text(send)
            with pytest.raises(WebSocketDisconnect) as closed:
                while True:
                    ws.receive_json()
            assert closed.value.code == code
        # The loop goes on: the trial reconnects and runs.
        with person.client.websocket_connect(trial["probe"]["socket"]) as ws:
            assert ws.receive_json()["type"] == "start"
            assert ws.receive_json()["type"] == "frame"


def test_targets_are_clamped_and_floods_are_cut_off(tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli, rate_hz=5.0) as env:
        person = open_person(env)
        trial = person.trial().json()["trial"]
        loop = env.client.app.state.probe
        with person.client.websocket_connect(trial["probe"]["socket"]) as ws:
            ws.receive_json()
            ws.send_json({"t": "target", "x": 50.0, "y": -50.0})
            ws.receive_json()
            assert loop.engine.get(trial["token"]).target.tolist() == pytest.approx([0.95, -0.95])
            with pytest.raises(WebSocketDisconnect) as closed:
                for _ in range(2000):
                    ws.send_json({"t": "target", "x": 0.1, "y": 0.1})
                while True:
                    ws.receive_json()
            assert closed.value.code == 4429


def test_no_socket_without_the_session_or_for_a_watch_trial(tmp_path: Path, sqlite_url: str,
                                                            stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli, mode='"watch"') as env:
        person = open_person(env)
        trial = person.trial().json()["trial"]
        assert trial["mode"] == "watch" and trial["probe"] is None
        url = f"/study/test-study/api/trials/{trial['token']}/probe"
        for client, code in ((person.client, 4409), (open_person(env).client, 4404)):
            with client.websocket_connect(url) as ws, pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
            assert closed.value.code == code
        stranger = person.client.__class__(env.client.app)
        with stranger.websocket_connect(url) as ws, pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
        assert closed.value.code == 4401
        with person.client.websocket_connect(url, headers={"origin": "https://evil.example"}) as ws, \
                pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_json()
        assert closed.value.code == 4403


def test_a_trial_run_on_by_another_process_is_picked_up_from_its_record(tmp_path: Path) -> None:
    from datetime import UTC, datetime

    from app.probe.engine import RUNNING
    from app.probe.loop import ProbeLoop

    now = datetime.now(UTC)
    first, second = ProbeLoop(tmp_path), ProbeLoop(tmp_path)  # two worker processes of one site
    args = ("study", "tok1", "scripted_pd", 6, 11, 5.0, [3, 1, 2, 6, 5, 4], 2)
    run = first.open_run(*args)
    run.state = RUNNING
    first.tick()
    first.pause(run, now)  # the connection drops: saved at step 1
    other = second.open_run(*args)  # the reload lands on the other process
    assert other.step == 1
    other.state = RUNNING
    for _ in range(3):
        second.tick()
    second.pause(other, now)
    again = first.open_run(*args)  # and back: the first process's paused copy is stale
    assert again.step == 4 and np.array_equal(again.frames[:5], other.frames[:5])
