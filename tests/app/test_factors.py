"""Conditions with more factors than the algorithm (issue 18, item 3): the study file's
``[factors]``, the names of the combinations, stimulus sets rendered per condition (team size,
clutter and length really differ), scoring over each condition's own video length, and ``serve``
building such a set. (Catch trials across the blocks: ``test_factors_catch.py``.)"""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import pytest
from sqlalchemy import select

from app.storage.models import Trial, utcnow
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import sync_study
from tests.app.flow import Person
from tests.app.study_env import definition_error, env_for_file, write_study_file

# The set below: scripted_pd x n_agents [6, 12] x seconds [1, 2], at 5 fps.
FACTORS = "\n[factors]\nn_agents = [6, 12]\nseconds = [1.0, 2.0]\n"
VIDEO = "\n[video]\nfps = 5\nsize = 32\nformats = [\"mp4\"]\n"


def factor_file(path: Path, stimuli: Path, factors: str = FACTORS, video: str = VIDEO,
                **overrides: object) -> Path:
    top = {"n_agents": None, "conditions": '["scripted_pd"]', **overrides}
    return write_study_file(path, stimuli, extra=video + factors, **top)


# ------------------------------------------------------------------------------ the study file

def test_factors_cross_the_algorithms_and_name_each_condition(tmp_path: Path, fake_set: Path) -> None:
    path = factor_file(tmp_path / "s.toml", fake_set, conditions='["scripted_pd", "naive"]',
                       factors='\n[factors]\nclutter = ["none", "high"]\n')
    definition = load_study_definition(path)
    specs = definition.condition_specs(definition.conditions)
    assert [s.name for s in specs] == ["scripted_pd/no-clutter", "scripted_pd/high-clutter",
                                       "naive/no-clutter", "naive/high-clutter"]
    assert [(s.algorithm, s.clutter, s.n_agents, s.seconds) for s in specs][1] == (
        "scripted_pd", "high", 6, 5.0)
    both = load_study_definition(factor_file(tmp_path / "t.toml", fake_set))
    assert [s.name for s in both.condition_specs(("ours",))] == [
        "ours/6-agents/1s", "ours/6-agents/2s", "ours/12-agents/1s", "ours/12-agents/2s"]


def test_a_study_without_factors_keeps_its_algorithm_names(tmp_path: Path, fake_set: Path) -> None:
    definition = load_study_definition(write_study_file(tmp_path / "s.toml", fake_set))
    specs = definition.condition_specs(definition.conditions)
    assert [s.name for s in specs] == ["scripted_pd", "naive"]
    assert {(s.n_agents, s.clutter, s.seconds) for s in specs} == {(6, "none", 5.0)}


@pytest.mark.parametrize(("factors", "overrides", "phrase"), [
    ('speed = [1, 2]', {}, "unknown factor 'speed'"),
    ('n_agents = [1, 6]', {}, "greater than or equal to 2"),
    ('n_agents = [6, 21]', {}, "less than or equal to 20"),
    ('seconds = [0.0, 5.0]', {}, "greater than 0"),
    ('seconds = [5.0, 90.0]', {}, "less than or equal to 60"),
    ('clutter = ["none", "lots"]', {}, "'none', 'medium' or 'high'"),
    ('clutter = ["high", "high"]', {}, "two conditions would be identical"),
    ('seconds = [5.0, 5]', {}, "two conditions would be identical"),
    ('seconds = [1.25, 1.2500001]', {}, "the same name"),
    ('clutter = ["high"]', {}, "at least two levels"),
    ('n_agents = [6, 12]', {"n_agents": "6"}, "set study-wide and listed in [factors]"),
])
def test_bad_factors_are_clear_errors(tmp_path: Path, fake_set: Path, factors: str,
                                      overrides: dict, phrase: str) -> None:
    path = factor_file(tmp_path / "bad.toml", fake_set, factors=f"\n[factors]\n{factors}\n",
                       **overrides)
    message = definition_error(path)
    assert "factors" in message and phrase in message, message


def test_a_factor_set_in_video_and_in_factors_is_refused(tmp_path: Path, fake_set: Path) -> None:
    path = factor_file(tmp_path / "bad.toml", fake_set, video='\n[video]\nclutter = "high"\n',
                       factors='\n[factors]\nclutter = ["none", "high"]\n')
    with pytest.raises(ValueError, match=r"video\.clutter is set study-wide"):
        load_study_definition(path)


def test_the_default_study_file_documents_factors() -> None:
    text = (Path(__file__).parents[2] / "app" / "studies" / "default.toml").read_text()
    assert "# [factors]" in text and 'clutter = ["none", "high"]' in text


# ------------------------------------------------------------------- a set built per condition

@pytest.fixture(scope="module")
def factor_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from training.render.stimuli import build_stimulus_set

    root = tmp_path_factory.mktemp("factors") / "set"
    study = tmp_path_factory.mktemp("factors-study")
    definition = load_study_definition(factor_file(study / "s.toml", root))
    specs = definition.condition_specs(definition.conditions)
    build_stimulus_set(root, ["scripted_pd"], demos=0, trials=1, n_agents=6, seed=5, size=32,
                       seconds=1.0, fps=5, formats=("mp4",), workers=1, progress=False, catch=1,
                       conditions=[s.as_dict() for s in specs])
    return root


def test_each_condition_is_rendered_with_its_team_size_and_length(factor_set: Path) -> None:
    stimuli = load_stimulus_set(factor_set)
    assert stimuli.has_factors
    assert set(stimuli.conditions) == {"scripted_pd/6-agents/1s", "scripted_pd/6-agents/2s",
                                       "scripted_pd/12-agents/1s", "scripted_pd/12-agents/2s"}
    frames = {}
    for name, spec in stimuli.conditions.items():
        (trial,) = stimuli.of(name, "trial")
        (catch,) = stimuli.catch_for(name)
        for entry in (trial, catch):
            assert entry.n_agents == spec["n_agents"] == len(entry.labels)
            video = iio.imread(stimuli.media_dir / entry.question["mp4"])
            assert video.shape[0] == round(spec["seconds"] * 5)
            frames[name, entry.role] = video.shape[0]
    # A 2-s condition's videos have twice the frames of the 1-s one's.
    assert frames["scripted_pd/12-agents/2s", "trial"] == 2 * frames["scripted_pd/12-agents/1s", "trial"]
    manifest = json.loads((factor_set / "manifest.json").read_text())
    files = [n for s in manifest["stimuli"] for n in (*s["files"]["question"].values(),
                                                      *s["files"]["review"].values())]
    assert len(set(files)) == len(files)  # no two conditions share a file


def test_episodes_of_a_12_agent_condition_have_12_agents(factor_set: Path) -> None:
    from sim.rollout import rollout
    from sim.scenario import LeaderFollowerConfig
    from training.controllers import load_controller

    stimuli = load_stimulus_set(factor_set)
    (trial,) = stimuli.of("scripted_pd/12-agents/1s", "trial")
    episode = rollout(load_controller("scripted_pd"), LeaderFollowerConfig(
        n_agents=trial.n_agents, goal_at_top=True), 1, int(trial.seed))
    assert episode.positions.shape[-2] == 12 == trial.n_agents


def test_training_loader_checks_a_set_with_factors(factor_set: Path, tmp_path: Path) -> None:
    from training.render.manifest import ManifestError, load_manifest

    assert len(load_manifest(factor_set, check_files=True)["conditions"]) == 4
    broken = json.loads((factor_set / "manifest.json").read_text())
    broken["stimuli"][0]["condition"] = "nowhere"
    (tmp_path / "manifest.json").write_text(json.dumps(broken))
    with pytest.raises(ManifestError, match="not among"):
        load_manifest(tmp_path)


def test_sync_refuses_a_set_built_without_the_factors(tmp_path: Path, sqlite_url: str,
                                                      fake_set: Path) -> None:
    from app.storage.db import Database

    definition = load_study_definition(factor_file(tmp_path / "s.toml", fake_set))
    db = Database(sqlite_url)
    try:
        with pytest.raises(ValueError, match=r"built without them"), db.write() as session:
            sync_study(session, definition, load_stimulus_set(fake_set))
    finally:
        db.dispose()


def test_sync_refuses_a_condition_rendered_otherwise(tmp_path: Path, sqlite_url: str,
                                                     factor_set: Path) -> None:
    from app.storage.db import Database

    definition = load_study_definition(factor_file(
        tmp_path / "s.toml", factor_set, factors="\n[factors]\nn_agents = [6, 12]\nseconds = [1.0, 3.0]\n"))
    db = Database(sqlite_url)
    try:
        with pytest.raises(ValueError, match=r"no videos for condition scripted_pd/6-agents/3s"), \
                db.write() as session:
            sync_study(session, definition, load_stimulus_set(factor_set))
    finally:
        db.dispose()


def _leader(env, token: str) -> int:  # noqa: ANN001
    with env.db.read() as s:
        return s.scalars(select(Trial).where(Trial.token == token)).one().stimulus.leader_label


def test_scores_count_down_over_each_conditions_own_length(tmp_path: Path, sqlite_url: str,
                                                           factor_set: Path) -> None:
    path = factor_file(tmp_path / "study.toml", factor_set, demos="0", trials="1")
    env = env_for_file(tmp_path, sqlite_url, path, factor_set)
    db, study = env.db, env.study
    assert [s.seconds for s in study.specs] == [1.0, 2.0, 1.0, 2.0]
    seen = {}
    with env.client:
        for i in range(4):  # one participant per condition (least filled first)
            person = Person(env.client.app)
            if i == 0:  # the instructions name every team size and length
                assert person.start_direct().status_code == 303
                assert person.consent().status_code == 303
                text = person.get("/instructions").text
                assert "6 or 12 robots" in text and "for 1 or 2 seconds" in text
                assert person.pass_check().status_code == 303
                person.page_csrf("/task")
            else:
                person.begin()
            trial = person.trial().json()["trial"]
            token = trial["token"]
            assert trial["n_agents"] == len(trial["labels"])
            if trial["seconds"] == 2.0:
                # 1.2 s of a 2-s video: 0.8 s left, a whole second -> 50 points of 100.
                assert person.stop(token, 1.2).status_code == 200
                answer = person.answer(token, _leader(env, token), video_time=1.2)
            else:
                # 1.7 s is past the end of a 1-s video (0.5 s of slack): refused.
                late = person.answer(token, _leader(env, token), video_time=1.7)
                assert late.status_code == 422 and "1-s video" in late.text
                assert person.stop(token, 0.5).status_code == 200
                answer = person.answer(token, _leader(env, token), video_time=0.5)
            assert answer.status_code == 200, answer.text
            seen[trial["seconds"], trial["n_agents"]] = answer.json()["score"]
    # With the study-wide 1-s length a 2-s video's 1.2 s would be past the end; with 5 s, 80.
    assert seen == {(1.0, 6): 100, (2.0, 6): 50, (1.0, 12): 100, (2.0, 12): 50}
    from app.researcher.exports import collect

    with db.read() as session:
        export = collect(session, study, "secret", utcnow())
    # Between subjects participants.csv says what each one's condition shows.
    assert {(r["condition"], r["algorithm"], r["n_agents"], r["clutter"], r["seconds"])
            for r in export.participants.dicts()} == {
        (c.name, "scripted_pd", c.n_agents, "none", c.seconds) for c in study.specs}
    assert {(r["condition"], r["seconds"]) for r in export.trials.dicts()} == {
        (c.name, c.seconds) for c in study.specs}
    # The AI comparison re-rolls each condition's algorithm with the condition's team size.
    from app.researcher.human_vs_ai import human_vs_ai_table

    with db.read() as session:
        ai = human_vs_ai_table(session, study, "secret").dicts()
    assert sorted(r["condition"] for r in ai) == sorted(c.name for c in study.specs)
    env.db.dispose()


def test_serve_builds_a_missing_set_per_condition(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from app.server import ensure_stimuli
    from tests.app.study_env import make_settings

    root = tmp_path / "built"
    path = factor_file(tmp_path / "s.toml", root, demos="0", trials="1", seed="3",
                       factors="\n[factors]\nseconds = [1.0, 2.0]\n")
    definition = load_study_definition(path)
    stimuli = ensure_stimuli(definition, make_settings(tmp_path, "sqlite://", path), progress=False)
    assert {n: c["seconds"] for n, c in stimuli.conditions.items()} == {
        "scripted_pd/1s": 1.0, "scripted_pd/2s": 2.0}
    assert [len(stimuli.of(n, "trial")) for n in stimuli.conditions] == [1, 1]


def test_serve_prepare_only_builds_and_syncs_then_exits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture) -> None:
    """`leaderid serve --prepare-only`: the videos of every condition are built and the study synced
    before it goes live; nothing is served; a second call finds everything ready."""
    from sqlalchemy import create_engine, text

    from app.cli import main
    from app.settings import get_settings

    root = tmp_path / "built"
    path = factor_file(tmp_path / "s.toml", root, demos="0", trials="1", seed="3",
                       factors="\n[factors]\nseconds = [1.0, 2.0]\n")
    data = tmp_path / "data"
    monkeypatch.setenv("LEADERID_DATA_DIR", str(data))
    monkeypatch.delenv("DATABASE_URL", raising=False)
    monkeypatch.setenv("LEADERID_SECRET_KEY", "test-secret-key")
    get_settings.cache_clear()
    try:
        assert main(["serve", "--prepare-only", "--study", str(path)]) == 0
        first = (root / "manifest.json").stat().st_mtime_ns
        assert main(["serve", "--prepare-only", "--study", str(path)]) == 0
        url = get_settings().resolved_database_url()
    finally:
        get_settings.cache_clear()
    printed = capsys.readouterr().out
    assert printed.count("'test-study': 2 stimuli ready") == 2 and "without --prepare-only" in printed
    assert (root / "manifest.json").stat().st_mtime_ns == first  # built once
    engine = create_engine(url)
    with engine.connect() as conn:
        names = sorted(r[0] for r in conn.execute(text("SELECT algorithm FROM conditions")))
    engine.dispose()
    assert names == ["scripted_pd/1s", "scripted_pd/2s"]
