"""Catch trials across the blocks of a within-subjects study (issue 18, items 1 and 3): mixed in
at places that cover every block, reported apart, and the exclusion rule applied in the power plan,
the figure and ``leaderid export``."""

from __future__ import annotations

import csv
import io
from collections import Counter
from pathlib import Path

import imageio.v3 as iio
import pytest
from sqlalchemy import select

from app.storage.models import Trial, utcnow
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person, complete_session, wrong_label
from tests.app.researcher_client import export_command, export_csvs, sign_in
from tests.app.study_env import build_env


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
        assert sign_in(env.client, "test-researcher-token").status_code == 303
        files = export_csvs(env.client, "trials.csv", "summary.csv", "catch.csv",
                            "repeated-measures.csv")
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

    env = build_env(tmp_path, sqlite_url, within_catch_set, trials="2", catch_trials="2")
    with env.client:
        for i in range(6):  # 3 per condition; participants 0 and 1 fail a catch trial
            # Participants 0 and 3 miss their first scored trial, so accuracies differ among all
            # six and among the four kept, wherever the catch trials fall (the plan needs spread).
            scored = Counter()

            def choose(leader: int, role: str, n: int, i: int = i, scored: Counter = scored) -> int:
                scored[role] += 1
                wrong = (role == "catch" and i < 2) or (role == "trial" and i % 3 == 0
                                                        and scored["trial"] == 1)
                return wrong_label(leader) if wrong else leader

            complete_session(env, choose)
        with env.db.read() as session:
            export = collect(session, env.study, "secret", utcnow())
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

    env = build_env(tmp_path, sqlite_url, within_catch_set, design='"within"', trials=None,
                    trials_per_block="1", catch_trials="2")
    with env.client:
        for i in range(3):
            complete_session(env, lambda leader, role, n, i=i: wrong_label(leader)
                             if (role == "catch") == (i == 0) else leader)
    export_command(env, monkeypatch, tmp_path / "out")
    printed = capsys.readouterr().out
    assert "GEE naive vs scripted_pd (exclusions none)" in printed
    assert "GEE naive vs scripted_pd (exclusions catch)" in printed
    rows = list(csv.DictReader(io.StringIO((tmp_path / "out" / "repeated-measures.csv").read_text())))
    assert [r["exclusions"] for r in rows] == ["none", "catch"]


