"""With the real stimulus builder (``training.render.stimuli``, when installed): a set it writes loads in
the site and a participant goes through it. The other tests use their own small sets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from sqlalchemy import select

from app.storage.models import Answer
from tests.app.flow import Person
from tests.app.study_env import build_env

pytestmark = pytest.mark.slow


def test_a_built_set_runs_in_the_site(tmp_path: Path, sqlite_url: str) -> None:
    stimuli = pytest.importorskip("training.render.stimuli")
    root = tmp_path / "set"
    stimuli.build_stimulus_set(root, ["scripted_pd"], demos=1, trials=2, size=64, seconds=2.0,
                               fps=10, workers=1, progress=False)
    env = build_env(tmp_path, sqlite_url, root, conditions='["scripted_pd"]')
    with env.client:
        person = Person(env.client.app)
        person.begin()
        results = person.play_all(choice=2)
        assert len(results) == 3
        for result in results:
            assert person.client.get(result["review"]["webm"]).status_code == 200
    manifest = json.loads((root / "manifest.json").read_text())
    leaders = {s["leader_label"] for s in manifest["stimuli"]}
    with env.db.read() as s:
        stored = s.scalars(select(Answer)).all()
        assert {a.leader_label for a in stored} <= leaders and len(stored) == 3
    env.db.dispose()
