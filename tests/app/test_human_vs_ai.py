"""Human vs AI: the Scalable-LSTM on the stimuli people saw; a stimulus that does not re-roll into
its manifest entry is refused; ``leaderid export`` writes it all."""

from __future__ import annotations

import csv
import json
import math
import random
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from sqlalchemy import update

from app.cli import main
from app.researcher.human_vs_ai import human_vs_ai_table
from app.settings import get_settings
from app.storage.models import Stimulus
from app.study.artifacts import reroll_episode
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person
from tests.app.research_env import play, roomy
from tests.app.study_env import Env
from training.adversary.networks import load_adversary
from training.render.stimulus_task import display_labels

ALGORITHM = "scripted_pd"


@pytest.fixture(scope="module")
def true_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small stimulus set whose manifest entries are real episodes (leader, goal, success),
    numbered as the stimulus builder numbers them: a permutation of 1..n per stimulus."""
    root = tmp_path_factory.mktemp("true-set") / "set"
    manifest_path = write_fake_stimulus_set(root, (ALGORITHM,), demos=1, trials=2)
    manifest = json.loads(manifest_path.read_text())
    for entry in manifest["stimuli"]:
        episode = reroll_episode(ALGORITHM, entry["n_agents"], entry["seed"])
        labels = display_labels(3, ALGORITHM, entry["role"], entry["index"], entry["n_agents"]).tolist()
        entry.update(leader_label=labels[episode.leader_slot], labels=labels,
                     goal=[round(v, 6) for v in episode.goal], success=episode.success)
    assert any(e["labels"] != sorted(e["labels"]) for e in manifest["stimuli"])
    manifest_path.write_text(json.dumps(manifest))
    return root


@pytest.fixture
def ai_env(tmp_path: Path, sqlite_url: str, true_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, sqlite_url, true_set, conditions=f'["{ALGORITHM}"]') as built:
        yield built


def play_two(env: Env) -> None:
    rng = random.Random(5)
    for _ in range(2):
        p = Person(env.client.app)
        p.begin()
        play(p, rng)
        assert p.questionnaire().status_code == 303


def test_human_vs_ai_rows(ai_env: Env) -> None:
    play_two(ai_env)
    with ai_env.db.read() as session:
        table = human_vs_ai_table(session, ai_env.study, "k")
    rows = table.dicts()
    assert len(rows) == 2 * 3
    model = load_adversary("scalable_lstm")
    with ai_env.db.read() as session:
        numbering = {st.seed: st.labels for st in session.query(Stimulus)}
    for row in rows:
        episode = reroll_episode(ALGORITHM, 6, row["stimulus_seed"])
        labels = numbering[row["stimulus_seed"]]
        assert row["true_leader"] == labels[episode.leader_slot]
        with torch.no_grad():
            probs = model.predict_proba(torch.from_numpy(episode.positions)[None])[0]
        # At stop: exactly the frames the person had seen (10 Hz frames over the 2-s video).
        frames = min(50, math.floor(row["watched_s"] / 2.0 * 50 + 1e-9)) + 1
        assert row["ai_frames_at_stop"] == frames
        for when, frame in (("at_stop", frames - 1), ("full", 50)):
            slot = int(probs[frame].argmax())
            assert row[f"ai_choice_{when}"] == labels[slot]
            assert row[f"ai_confidence_{when}"] == pytest.approx(100 * float(probs[frame, slot]), rel=1e-5)
            assert row[f"ai_correct_{when}"] == (labels[slot] == row["true_leader"])
            assert 0.0 <= row[f"ai_p_leader_{when}"] <= 1.0
        assert row["agree_at_stop"] == (row["human_choice"] == row["ai_choice_at_stop"])


def test_mismatch_is_refused(ai_env: Env, true_set: Path) -> None:
    play_two(ai_env)
    with ai_env.db.write() as session:  # a stored leader that is not the episode's
        stim = session.query(Stimulus).filter(Stimulus.role == "trial").order_by(Stimulus.index).first()
        key, wrong = stim.stimulus_key, stim.labels[(stim.labels.index(stim.leader_label) + 1) % 6]
        session.execute(update(Stimulus).where(Stimulus.id == stim.id).values(leader_label=wrong))
    with ai_env.db.read() as session, pytest.raises(ValueError, match="refused") as refused:
        human_vs_ai_table(session, ai_env.study, "k")
    assert key in str(refused.value) and "leader label (stored)" in str(refused.value)


def test_export_command(ai_env: Env, monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    play_two(ai_env)
    monkeypatch.setenv("LEADERID_DATA_DIR", str(ai_env.settings.data_dir))
    monkeypatch.setenv("DATABASE_URL", ai_env.db.url)
    monkeypatch.setenv("LEADERID_SECRET_KEY", "test-secret-key")
    get_settings.cache_clear()
    try:
        out = tmp_path / "out"
        assert main(["export", "--study", "test-study", "--out", str(out)]) == 0
        printed = capsys.readouterr().out
        assert "2 completed, 4 scored answers" in printed
        names = {p.name for p in out.iterdir()}
        assert {"trials.csv", "participants.csv", "summary.csv", "condition-tests.csv",
                "data-dictionary.csv", "human-study.png", "human-vs-ai.csv", "human-vs-ai.png",
                "human-vs-ai-seeds.csv"} == names
        with (out / "data-dictionary.csv").open() as f:
            covered = {(r["file"], r["column"]) for r in csv.DictReader(f)}
        with (out / "human-vs-ai.csv").open() as f:
            reader = csv.DictReader(f)
            assert sum(1 for _ in reader) == 6
            assert {("human-vs-ai.csv", c) for c in reader.fieldnames} <= covered
        with (out / "human-vs-ai-seeds.csv").open() as f:  # the committed store's seeds, per condition
            reader = csv.DictReader(f)
            assert [r["measure"] for r in reader] == ["full", "at_stop"]
            assert {("human-vs-ai-seeds.csv", c) for c in reader.fieldnames} <= covered
        # The same pseudonyms as the site's (same secret).
        with (out / "trials.csv").open() as f, (out / "human-vs-ai.csv").open() as g:
            assert {r["participant_id"] for r in csv.DictReader(f)} == \
                {r["participant_id"] for r in csv.DictReader(g)}
        # A mismatch: the other files are written, the AI file is refused, exit status 2.
        manifest = true_set_manifest(ai_env)
        data = json.loads(manifest.read_text())
        original = manifest.read_text()
        entry = data["stimuli"][1]
        entry["goal"] = [entry["goal"][0] + 0.5, entry["goal"][1]]
        manifest.write_text(json.dumps(data))
        try:
            again = tmp_path / "again"
            assert main(["export", "--study", "test-study", "--out", str(again)]) == 2
        finally:
            manifest.write_text(original)
        err = capsys.readouterr().err
        assert "refused" in err and "goal" in err and "--no-ai" in err
        assert (again / "trials.csv").is_file() and not (again / "human-vs-ai.csv").exists()
        assert not (again / "human-vs-ai-seeds.csv").exists()
        assert main(["export", "--study", "test-study", "--out", str(again), "--no-ai"]) == 0
        assert main(["export", "--study", "missing", "--out", str(again)]) == 2
        assert "no study 'missing'" in capsys.readouterr().err
    finally:
        get_settings.cache_clear()


def true_set_manifest(env: Env) -> Path:
    from sqlalchemy import select

    from app.storage.models import Study

    with env.db.read() as session:
        return Path(session.scalar(select(Study.manifest_path)))


@pytest.mark.slow
def test_a_built_set_rerolls_exactly(tmp_path: Path, sqlite_url: str) -> None:
    """With the real stimulus builder, every stimulus re-rolls into its manifest entry."""
    from training.render.stimuli import build_stimulus_set

    root = tmp_path / "built"
    build_stimulus_set(root, ["scripted_pd", "zheng"], demos=1, trials=2, size=64, seconds=2.0,
                       fps=10, workers=1, progress=False)
    with roomy(tmp_path, sqlite_url, root, conditions='["scripted_pd", "zheng"]') as env:
        play_two(env)
        with env.db.read() as session:
            rows = human_vs_ai_table(session, env.study, "k").dicts()
    assert len(rows) == 6 and {r["condition"] for r in rows} == {"scripted_pd", "zheng"}
