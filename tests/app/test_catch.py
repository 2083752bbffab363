"""Catch trials (issue 18, item 1): K attention checks mixed in among the scored videos at places
that vary per participant, scored like the others, reported apart (catch.csv), the study's
exclusion rule applied in participants.csv and in every summary (with and without exclusions);
the browser cannot tell a catch trial from another before answering; bad keys are named."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from app.researcher.exports import collect, write_export
from app.storage.db import Database
from app.storage.models import Stimulus, utcnow
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import sync_study
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person, complete_session, leaders, wrong_label
from tests.app.researcher_client import export_command, export_csvs, sign_in
from tests.app.study_env import build_env, definition_error, write_study_file


@pytest.fixture(scope="module")
def catch_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("catch") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=3, seconds=2.0,
                            formats=("mp4",), catch=2)
    return root


def test_catch_trials_are_mixed_in_scored_reported_apart_and_exclude(tmp_path: Path, db_url: str,
                                                                     catch_set: Path) -> None:
    env = build_env(tmp_path, db_url, catch_set, trials="3", catch_trials="2",
                    exclude_if_catch_failed="1")
    places: set[tuple[int, ...]] = set()
    seen: list[dict] = []
    with env.client:
        people = [Person(env.client.app) for _ in range(6)]
        for i, person in enumerate(people):
            person.begin()
            known = leaders(env)
            state = person.trial().json()
            assert state["total"] == 1 + 3 + 2
            where = []
            while True:
                state = person.trial().json()
                if state["trial"] is None:
                    break
                trial = state["trial"]
                seen.append(trial)
                leader, role = known[trial["token"]]
                if role == "catch":
                    where.append(trial["position"])
                # Participant 0 fails one catch trial, participant 1 both; everyone else is right.
                failing = role == "catch" and (i == 1 or (i == 0 and len(where) == 1))
                assert person.stop(trial["token"]).status_code == 200
                answer = person.answer(trial["token"], wrong_label(leader) if failing else leader)
                assert answer.status_code == 200
                body = answer.json()
                assert body["correct"] is (not failing)
                assert (body["score"] > 0) is (not failing)  # scored like any other video
            assert len(where) == 2 and all(p >= 1 for p in where)  # never among the demos
            places.add(tuple(where))
            assert person.questionnaire().status_code == 303
        researcher = env.client
        assert sign_in(researcher, "test-researcher-token").status_code == 303
        export = export_csvs(researcher, "trials.csv", "participants.csv", "summary.csv",
                             "catch.csv", "condition-tests.csv", "data-dictionary.csv")
        page = researcher.get("/researcher/studies/test-study")
        assert page.status_code == 200
        assert 'id="catch"' in page.text and 'id="figures-completed-excluded"' in page.text
        assert "excluded: failed 2 of 2 catch trials" in page.text
        with env.db.read() as session:  # `leaderid export` and the bundle write the same tables
            written = write_export(collect(session, env.study, env.settings.secret(), utcnow()),
                                   tmp_path / "out", plots=False)
        assert "catch.csv" in {path.name for path in written}
    env.db.dispose()
    assert len(places) > 1  # the catch trials' places vary across participants
    # The browser sees a catch trial exactly like another: the same keys, nothing about its role.
    assert {tuple(sorted(t)) for t in seen} == {tuple(sorted(seen[0]))}
    assert all("catch" not in str(t).lower() for t in seen)

    trials = export["trials.csv"]
    assert [t["phase"] for t in trials].count("catch") == 6 * 2
    assert {t["condition"] for t in trials if t["phase"] == "catch"} == {"scripted_pd", "naive"}
    parts = {p["participant_id"]: p for p in export["participants.csv"]}
    by_order = [parts[pid] for pid in dict.fromkeys(t["participant_id"] for t in trials)]
    assert all(p["scored_answers"] == "3" and p["catch_answers"] == "2" for p in by_order)
    failed = {p["participant_id"]: p["catch_failed"] for p in by_order}
    assert sorted(failed.values()) == ["0", "0", "0", "0", "1", "2"]
    for p in by_order:
        assert p["accuracy"] == "1.0"  # catch answers are not in the condition figures
        assert p["excluded"] == ("1" if p["catch_failed"] != "0" else "0")
        if p["excluded"] == "1":
            assert p["exclusion_reason"] == (f"failed {p['catch_failed']} of 2 catch trials "
                                             f"(exclude_if_catch_failed = 1)")
        else:
            assert p["exclusion_reason"] == ""
    excluded_in = {c: sum(p["excluded"] == "1" for p in by_order if p["condition"] == c)
                   for c in ("scripted_pd", "naive")}
    summary = {(r["sample"], r["exclusions"], r["condition"]): r for r in export["summary.csv"]}
    for condition in ("scripted_pd", "naive"):
        assert summary[("completed", "none", condition)]["participants"] == "3"
        assert summary[("completed", "none", condition)]["answers"] == "9"
        kept = 3 - excluded_in[condition]
        assert summary[("completed", "catch", condition)]["participants"] == str(kept)
        assert summary[("completed", "catch", condition)]["answers"] == str(3 * kept)
    catch = {(r["sample"], r["condition"]): r for r in export["catch.csv"]}
    assert catch[("completed", "all")]["catch_answers"] == "12"
    assert catch[("completed", "all")]["catch_correct"] == "9"
    assert catch[("completed", "all")]["excluded"] == "2"
    assert catch[("completed", "all")]["rule"] == "exclude_if_catch_failed = 1 of 2"
    assert {r["exclusions"] for r in export["condition-tests.csv"]} == {"none", "catch"}
    described = {(r["file"], r["column"]) for r in export["data-dictionary.csv"]}
    assert {("catch.csv", "catch_accuracy"), ("participants.csv", "exclusion_reason"),
            ("summary.csv", "exclusions")} <= described


def test_catch_media_use_the_same_endpoints_and_aliases(tmp_path: Path, sqlite_url: str,
                                                        catch_set: Path) -> None:
    env = build_env(tmp_path, sqlite_url, catch_set, trials="3", catch_trials="2")
    with env.client:
        person = Person(env.client.app)
        person.begin()
        known = leaders(env)
        with env.db.read() as s:
            real = {t for row in s.execute(select(Stimulus.question_token, Stimulus.review_token,
                                                  Stimulus.poster_token)).all() for t in row}
        kinds = set()
        while True:
            trial = person.trial().json()["trial"]
            if trial is None:
                break
            urls = [v for v in trial.values() if isinstance(v, str) and "/media/" in v]
            assert urls, trial
            for url in urls:
                assert not any(token in url for token in real)  # per-participant aliases only
                assert person.client.get(url).status_code in (200, 206)
            kinds.add(known[trial["token"]][1])
            assert person.stop(trial["token"]).status_code == 200
            assert person.answer(trial["token"], 1).status_code == 200
        assert kinds == {"demo", "trial", "catch"}
    env.db.dispose()


def test_default_has_no_catch_trials(tmp_path: Path, catch_set: Path) -> None:
    definition = load_study_definition(write_study_file(tmp_path / "s.toml", catch_set))
    assert definition.catch_trials == 0 and definition.catch_rule == 0
    two = load_study_definition(write_study_file(tmp_path / "t.toml", catch_set, catch_trials="2"))
    assert two.catch_rule == 1  # "fails >= 1 of K" unless the file says otherwise


@pytest.mark.parametrize(("overrides", "key", "phrase"), [
    ({"catch_trials": "-1"}, "catch_trials", "greater than or equal to 0"),
    ({"catch_trials": '"two"'}, "catch_trials", "valid integer"),
    ({"catch_trials": "2", "exclude_if_catch_failed": "3"}, "exclude_if_catch_failed",
     "more than catch_trials = 2"),
    ({"exclude_if_catch_failed": "1"}, "exclude_if_catch_failed", "no catch trials"),
])
def test_bad_catch_values_name_the_key(tmp_path: Path, catch_set: Path, overrides: dict,
                                       key: str, phrase: str) -> None:
    path = write_study_file(tmp_path / "bad.toml", catch_set, **overrides)
    message = definition_error(path)
    assert key in message and phrase in message, message


def test_sync_refuses_a_set_without_enough_catch_stimuli(tmp_path: Path, sqlite_url: str,
                                                         fake_set: Path) -> None:
    definition = load_study_definition(write_study_file(tmp_path / "s.toml", fake_set,
                                                        catch_trials="2"))
    db = Database(sqlite_url)
    try:
        with db.write() as s, pytest.raises(ValueError, match="catch_trials = 2, but the stimulus "
                                                             "set at .* has 0 catch stimuli"):
            sync_study(s, definition, load_stimulus_set(fake_set))
    finally:
        db.dispose()


def test_export_command_prints_both_summaries(tmp_path: Path, sqlite_url: str, catch_set: Path,
                                              monkeypatch: pytest.MonkeyPatch, capsys) -> None:  # noqa: ANN001
    env = build_env(tmp_path, sqlite_url, catch_set, trials="3", catch_trials="2")
    with env.client:
        for fail in (False, True):
            complete_session(env, lambda leader, role, n, fail=fail: wrong_label(leader)
                             if fail and role == "catch" else leader)
    export_command(env, monkeypatch, tmp_path / "out")
    printed = capsys.readouterr().out
    assert "without exclusions:" in printed and "with exclusions (exclude_if_catch_failed = 1):" in printed
    assert "catch trials: 2 of 4 right; 1 completed participants excluded (catch.csv)" in printed
    assert (tmp_path / "out" / "catch.csv").is_file()
