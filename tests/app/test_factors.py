"""Conditions with more factors than the algorithm (issue 18, item 3): the study file's
``[factors]``, the names of the combinations, stimulus sets rendered per condition (team size,
clutter and length really differ), scoring over each condition's own video length, and catch
trials mixed across the blocks of a within-subjects study."""

from __future__ import annotations

import csv
import io
import json
from collections import Counter
from pathlib import Path

import imageio.v3 as iio
import pytest
from sqlalchemy import select

from app.storage.models import Trial
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from tests.app.conftest import build_env, write_study_file
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person

# The set below: scripted_pd x n_agents [6, 12] x seconds [1, 2], at 5 fps.
FACTORS = "\n[factors]\nn_agents = [6, 12]\nseconds = [1.0, 2.0]\n"
VIDEO = "\n[video]\nfps = 5\nsize = 32\nformats = [\"mp4\"]\n"


def factor_file(path: Path, stimuli: Path, factors: str = FACTORS, video: str = VIDEO,
                **overrides: object) -> Path:
    top = {"n_agents": None, "conditions": '["scripted_pd"]', **overrides}
    written = write_study_file(path, stimuli, **top)
    written.write_text(written.read_text() + video + factors)
    return written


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
    with pytest.raises(ValueError) as caught:
        load_study_definition(path)
    assert "factors" in str(caught.value) and phrase in str(caught.value), str(caught.value)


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
    from fastapi.testclient import TestClient

    from app.storage.db import Database
    from app.web.main import create_app
    from tests.app.conftest import make_settings

    path = factor_file(tmp_path / "study.toml", factor_set, demos="0", trials="1")
    definition = load_study_definition(path)
    db = Database(sqlite_url)
    with db.write() as session:
        study = StudyContext.from_row(sync_study(session, definition, load_stimulus_set(factor_set)))
    assert [s.seconds for s in study.specs] == [1.0, 2.0, 1.0, 2.0]
    client = TestClient(create_app(make_settings(tmp_path, sqlite_url, path), db),
                        raise_server_exceptions=False)
    env = type("E", (), {"db": db, "client": client})()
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
        export = collect(session, study, "secret", _now())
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


# --------------------------------------------------------------------- catch within subjects

@pytest.fixture(scope="module")
def within_catch_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("within-catch") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=2, seconds=2.0,
                            formats=("mp4",), catch=2)
    return root


def test_catch_trials_are_mixed_across_the_blocks_and_reported_apart(
        tmp_path: Path, sqlite_url: str, within_catch_set: Path) -> None:
    env = build_env(tmp_path, sqlite_url, within_catch_set, design='"within"', trials=None,
                    trials_per_block="1", catch_trials="2")
    assert env.study.scored_trials == 4
    with env.client:
        for _ in range(3):  # the study takes 3 (participants_per_condition)
            person = Person(env.client.app)
            person.begin()
            person.play_all(choice=1)
            assert person.questionnaire().status_code == 303
        with env.db.read() as s:
            trials = s.scalars(select(Trial).order_by(Trial.participant_id, Trial.position)).all()
            by_person: dict[int, list[Trial]] = {}
            for t in trials:
                by_person.setdefault(t.participant_id, []).append(t)
            for plan in by_person.values():
                roles = [t.stimulus.role for t in plan]
                assert roles[0] == "demo" and sorted(roles[1:]) == ["catch", "catch", "trial", "trial"]
                blocks = [t.block for t in plan]
                assert blocks == sorted(blocks) and set(blocks[1:]) <= {1, 2}
                # Catch trial k is catch episode k: never the same one twice.
                catch = [t.stimulus_id for t in plan if t.stimulus.role == "catch"]
                assert len(set(catch)) == 2
        from tests.app.test_researcher import sign_in
        assert sign_in(env.client, "test-researcher-token").status_code == 303
        files = {}
        for name in ("trials.csv", "summary.csv", "catch.csv", "repeated-measures.csv"):
            response = env.client.get(f"/researcher/studies/test-study/export/{name}")
            assert response.status_code == 200, response.text[:300]
            files[name] = list(csv.DictReader(io.StringIO(response.text)))
    catch_rows = [t for t in files["trials.csv"] if t["phase"] == "catch"]
    assert len(catch_rows) == 6 and {t["algorithm"] for t in catch_rows} == {"leader_only"}
    # A catch answer counts in the condition of its block.
    assert all(t["condition"] in ("scripted_pd", "naive") and t["block"] in ("1", "2")
               for t in catch_rows)
    summary = {(r["sample"], r["exclusions"], r["condition"]): r for r in files["summary.csv"]}
    assert summary[("completed", "none", "naive")]["answers"] == "3"  # the catch answers are apart
    catch = {(r["sample"], r["condition"]): r for r in files["catch.csv"]}
    assert catch[("completed", "all")]["participants"] == "3"      # each participant once
    assert catch[("completed", "all")]["catch_answers"] == "6"
    assert (int(catch[("completed", "naive")]["catch_answers"])
            + int(catch[("completed", "scripted_pd")]["catch_answers"])) == 6
    assert {r["exclusions"] for r in files["repeated-measures.csv"]} == {"none", "catch"}
    env.db.dispose()


# ----------------------------------------------------------- exclusions in the plot and the plan

def test_power_plan_and_figure_apply_the_exclusion_rule_with_all_participants_beside(
        tmp_path: Path, sqlite_url: str, within_catch_set: Path) -> None:
    from app.researcher.exports import collect
    from app.researcher.plots import human_study_png
    from app.researcher.power_planning import accuracies_by_condition, monitor_power
    from tests.app.test_catch import _wrong, complete_session

    env = build_env(tmp_path, sqlite_url, within_catch_set, trials="2", catch_trials="2")
    with env.client:
        for i in range(6):  # 3 per condition; participant 0 and 1 fail a catch trial
            complete_session(env, lambda leader, role, n, i=i: _wrong(leader) if (
                (role == "catch" and i < 2) or (role == "trial" and (i + n) % 3 == 0)) else leader)
        with env.db.read() as session:
            export = collect(session, env.study, "secret", _now())
    assert sum(r["excluded"] for r in export.participants.dicts()) == 2
    kept, everyone = accuracies_by_condition(export, True), accuracies_by_condition(export)
    assert sum(map(len, kept.values())) == 4 and sum(map(len, everyone.values())) == 6
    view = monitor_power(export, "scripted_pd", "naive", "20")
    assert view.exclusions == "catch" and view.as_json()["exclusions"] == "catch"
    assert view.plan_all is not None and view.plan_all.n_a + view.plan_all.n_b == 6
    if view.plan is not None:  # the plan itself is from the participants the rule keeps
        assert view.plan.n_a + view.plan.n_b == 4
    # The figure: a row of panels with the exclusions above the one of all participants.
    with_rows = iio.imread(human_study_png(export))
    assert with_rows.shape[0] > 1.5 * iio.imread(human_study_png(
        type(export)(**{**export.__dict__, "summaries": [s for s in export.summaries
                                                         if s.exclusions == "none"]}))).shape[0]
    env.db.dispose()


def _now():  # noqa: ANN202
    from datetime import UTC, datetime

    return datetime.now(UTC)


def test_serve_builds_a_missing_set_per_condition(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from app.server import ensure_stimuli
    from tests.app.conftest import make_settings

    root = tmp_path / "built"
    path = factor_file(tmp_path / "s.toml", root, demos="0", trials="1", seed="3",
                       factors="\n[factors]\nseconds = [1.0, 2.0]\n")
    definition = load_study_definition(path)
    stimuli = ensure_stimuli(definition, make_settings(tmp_path, "sqlite://", path), progress=False)
    assert {n: c["seconds"] for n, c in stimuli.conditions.items()} == {
        "scripted_pd/1s": 1.0, "scripted_pd/2s": 2.0}
    assert [len(stimuli.of(n, "trial")) for n in stimuli.conditions] == [1, 1]


class _Definition:
    catch_trials = 2


class _Study:
    definition = _Definition()

    def __init__(self, has_factors: bool) -> None:
        self.has_factors = has_factors


@pytest.mark.parametrize("has_factors", [False, True])
def test_catch_places_cover_every_block_and_keep_the_scored_order(
        monkeypatch: pytest.MonkeyPatch, has_factors: bool) -> None:
    import secrets

    from app.participant import assignment

    pools = {10: [101, 102], 20: [201, 202]} if has_factors else {None: [901, 902]}
    monkeypatch.setattr(assignment, "_catch_stimuli", lambda session, study: pools)
    scored = [(1, 1), (2, 1), (3, 2), (4, 2)]  # (stimulus, block): conditions 10 then 20
    blocks, places = Counter(), Counter()
    for _ in range(400):
        mixed = assignment._mix_catch(None, _Study(has_factors), scored, [10, 20],
                                      secrets.SystemRandom())
        assert [m for m in mixed if m[0] < 100] == scored  # the scored videos keep their order
        assert [m[1] for m in mixed] == sorted(m[1] for m in mixed)  # blocks stay together
        catch = [(i, sid, block) for i, (sid, block) in enumerate(mixed) if sid > 100]
        assert len(catch) == 2 and catch[0][1] % 100 == 1 and catch[1][1] % 100 == 2
        for i, sid, block in catch:
            if has_factors:  # the catch video of the block's own condition
                assert sid // 100 == (1 if block == 1 else 2)
            blocks[block] += 1
            places[i] += 1
    assert set(blocks) == {1, 2} and set(places) == set(range(6))


def test_export_command_prints_the_model_without_and_with_exclusions(
        tmp_path: Path, sqlite_url: str, within_catch_set: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture) -> None:
    from tests.app.test_catch import _wrong, complete_session, export_command

    env = build_env(tmp_path, sqlite_url, within_catch_set, design='"within"', trials=None,
                    trials_per_block="1", catch_trials="2")
    with env.client:
        for i in range(3):
            complete_session(env, lambda leader, role, n, i=i: _wrong(leader)
                             if (role == "catch") == (i == 0) else leader)
    export_command(env, monkeypatch, tmp_path / "out")
    printed = capsys.readouterr().out
    assert "GEE naive vs scripted_pd (exclusions none)" in printed
    assert "GEE naive vs scripted_pd (exclusions catch)" in printed
    rows = list(csv.DictReader(io.StringIO((tmp_path / "out" / "repeated-measures.csv").read_text())))
    assert [r["exclusions"] for r in rows] == ["none", "catch"]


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
