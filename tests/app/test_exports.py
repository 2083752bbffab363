"""Exports: a study played by simulated participants comes out exactly as the database holds it."""

from __future__ import annotations

import csv
import io
import re
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest
from scipy import stats
from sqlalchemy import select

from app.researcher.exports import collect, write_export
from app.researcher.stats import holm, t_interval, wilson
from app.researcher.tables import Column, Table, neutralise, table_csv
from app.security import pseudonym
from app.storage.models import Answer, Participant, WorkerIdentity, utcnow
from tests.app.research_env import FORMULA, WORKER, roomy, simulate
from tests.app.study_env import Env


@pytest.fixture
def roomy_env(tmp_path: Path, db_url: str, fake_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, db_url, fake_set) as built:
        yield built


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def header(path: Path) -> list[str]:
    with path.open(newline="", encoding="utf-8") as f:
        return next(csv.reader(f))


def export_to(env: Env, out: Path) -> list[Path]:
    with env.db.read() as session:
        export = collect(session, env.study, env.settings.secret(), utcnow())
    return write_export(export, out)


def test_export_matches_database(roomy_env: Env, tmp_path: Path) -> None:
    simulate(roomy_env)
    out = tmp_path / "export"
    written = export_to(roomy_env, out)
    names = {p.name for p in written}
    assert names == {"trials.csv", "participants.csv", "summary.csv", "condition-tests.csv",
                     "data-dictionary.csv", "human-study.png"}
    assert (out / "human-study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    trials = read_csv(out / "trials.csv")
    people = read_csv(out / "participants.csv")
    secret = roomy_env.settings.secret()
    with roomy_env.db.read() as session:
        rows = session.execute(select(Answer, Participant.public_id).join(
            Participant, Answer.participant_id == Participant.id)).all()
        db_people = session.scalars(select(Participant)).all()
        worker_ids = session.scalars(select(WorkerIdentity.worker_id)).all()
    # Counts and sums, exactly.
    assert len(trials) == len(rows) == 6 * 3 + 2 + 1  # withdrawn answers are deleted
    assert sum(int(r["score"]) for r in trials) == sum(a.score for a, _ in rows)
    assert sum(int(r["correct"]) for r in trials) == sum(a.correct for a, _ in rows)
    assert sum(int(r["confidence"]) for r in trials) == sum(a.confidence for a, _ in rows)
    assert sum(int(r["replays"]) for r in trials) == sum(a.replays for a, _ in rows)
    # Times as written (issue 16): milliseconds whole, seconds to the millisecond.
    assert sum(int(r["space_to_click_ms"]) for r in trials) == sum(round(a.space_to_click_ms)
                                                                  for a, _ in rows)
    assert sorted(float(r["time_left_scored_s"]) for r in trials) == sorted(
        round(a.time_left_used, 3) for a, _ in rows)
    assert sorted(int(r["server_stop_ms"]) for r in trials) == sorted(
        round(a.server_stop_elapsed_ms) for a, _ in rows)
    assert sorted(int(r["server_answer_ms"]) for r in trials) == sorted(
        round(a.server_elapsed_ms) for a, _ in rows)
    assert {r["phase"] for r in trials} == {"demo", "scored"}
    assert sum(r["phase"] == "demo" for r in trials) == sum(a.is_demo for a, _ in rows)
    by_pid = {pseudonym(secret, public): a for a, public in rows}
    assert {r["participant_id"] for r in trials} == set(by_pid)
    # Per participant: one row each, totals equal to the database's.
    assert len(people) == len(db_people) == 10
    for p in db_people:
        row = next(r for r in people if r["participant_id"] == pseudonym(secret, p.public_id))
        mine = [a for a, public in rows if public == p.public_id]
        assert int(row["answers"]) == len(mine)
        assert int(row["total_score"]) == sum(a.score for a in mine if not a.is_demo)
        assert int(row["correct"]) == sum(a.correct for a in mine if not a.is_demo)
        assert row["stored_status"] == p.status
    statuses = sorted(r["status"] for r in people)
    assert statuses == sorted(["completed"] * 6 + ["in_progress", "abandoned", "withdrawn", "started"])
    # Pseudonyms only: no worker id, no public id anywhere in the files.
    blob = "".join(p.read_text() for p in out.glob("*.csv"))
    for secret_value in [*worker_ids, *(p.public_id for p in db_people)]:
        assert secret_value not in blob
    assert WORKER in worker_ids
    # Formula cells are neutralised, other text untouched.
    answers_q = [r["q_differences"] for r in people]
    assert "'" + FORMULA in answers_q and "'@SUM(A1)" in answers_q
    assert "leader moved first 3" in answers_q
    # Every file has a header; the dictionary covers every column of every file.
    dictionary = read_csv(out / "data-dictionary.csv")
    covered = {(r["file"], r["column"]) for r in dictionary}
    for path in out.glob("*.csv"):
        cols = header(path)
        assert cols and len(set(cols)) == len(cols)
        assert {(path.name, c) for c in cols} <= covered, path.name
        assert all(r["description"] for r in dictionary if r["file"] == path.name)
    assert {f for f, _ in covered} == {p.name for p in out.glob("*.csv")}
    test_rows = [r for r in dictionary if r["file"] == "condition-tests.csv" and r["column"] == "test"]
    assert "kruskal-wallis" in test_rows[0]["description"] and "independent" in test_rows[0]["description"]


def test_summary_from_trials(roomy_env: Env, tmp_path: Path) -> None:
    simulate(roomy_env, seed=3)
    out = tmp_path / "export"
    export_to(roomy_env, out)
    trials = [r for r in read_csv(out / "trials.csv") if r["phase"] == "scored"]
    people = {r["participant_id"]: r for r in read_csv(out / "participants.csv")}
    summary = read_csv(out / "summary.csv")
    assert {(r["sample"], r["condition"]) for r in summary} == {
        (s, c) for s in ("completed", "all") for c in ("scripted_pd", "naive")}
    for row in summary:
        mine = [t for t in trials if t["condition"] == row["condition"]
                and (row["sample"] == "all" or people[t["participant_id"]]["status"] == "completed")]
        assert int(row["answers"]) == len(mine)
        k = sum(int(t["correct"]) for t in mine)
        assert int(row["correct"]) == k
        assert int(row["participants"]) == len({t["participant_id"] for t in mine})
        if not mine:
            assert row["accuracy"] == "" and row["mean_score"] == ""
            continue
        assert float(row["accuracy"]) == pytest.approx(k / len(mine))
        scores = [float(t["score"]) for t in mine]
        assert float(row["mean_score"]) == pytest.approx(sum(scores) / len(scores))
        low, high = stats.t.interval(0.95, len(scores) - 1, loc=sum(scores) / len(scores),
                                     scale=stats.sem(scores))
        if len(scores) > 1 and stats.sem(scores) > 0:
            assert float(row["score_ci_low"]) == pytest.approx(low)
            assert float(row["score_ci_high"]) == pytest.approx(high)
        assert float(row["accuracy_ci_low"]) <= float(row["accuracy"]) <= float(row["accuracy_ci_high"])
    tests = read_csv(out / "condition-tests.csv")
    kw = [r for r in tests if r["test"] == "kruskal-wallis" and r["measure"] == "mean_score"]
    assert len(kw) == 1 and int(kw[0]["n_units"]) == 6


def test_intervals_known_values() -> None:
    # Wilson 95% for 8/10 is [0.490, 0.943] (Newcombe 1998); for 0/10 it starts at 0.
    e = wilson(8, 10)
    assert (round(e.low, 3), round(e.high, 3)) == (0.490, 0.943)
    assert wilson(0, 10).low == 0.0 and wilson(10, 10).high == 1.0
    assert wilson(0, 0).value is None
    values = [3.0, 5.0, 9.0, 1.0]
    t = t_interval(values)
    assert (t.low, t.high) == pytest.approx(stats.t.interval(0.95, 3, loc=4.5, scale=stats.sem(values)))
    assert t_interval([2.0]).low is None
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])


def test_formula_cells_neutralised() -> None:
    for text in ("=1+2", "+1", "-1+1", "@A1", "\tx", "\rx"):
        assert neutralise(text) == "'" + text
    assert neutralise("plain") == "plain" and neutralise("") == ""
    table = Table("t.csv", [Column("a", "string", "", ""), Column("b", "float", "", ""),
                            Column("c", "0/1", "", "")], [["=cmd|' /C calc'!A0", -1.5, True],
                                                          [None, float("nan"), False]])
    rows = list(csv.reader(io.StringIO(table_csv(table))))
    assert rows == [["a", "b", "c"], ["'=cmd|' /C calc'!A0", "-1.5", "1"], ["", "", "0"]]


def test_empty_study_exports_headers(sqlite_env: Env, tmp_path: Path) -> None:
    written = export_to(sqlite_env, tmp_path / "e")
    for path in written:
        if path.suffix == ".csv":
            assert header(path)
    assert read_csv(tmp_path / "e" / "trials.csv") == []


def test_time_columns_have_no_float_noise(roomy_env: Env, tmp_path: Path) -> None:
    """Issue 16: every time in milliseconds is a whole number, every time in seconds has exactly
    three decimals, and the data dictionary says so (the browser's performance.now() values
    are fractional, so the raw floats would print as e.g. 2015.7859999999998)."""
    simulate(roomy_env)
    with roomy_env.db.write() as session:  # a browser reading with float noise
        answer = session.scalars(select(Answer).order_by(Answer.id)).first()
        answer.client_play_ms = 2015.7859999999998
        answer.reported_video_time = 1.1 + 2.2  # 3.3000000000000003
    out = tmp_path / "export"
    export_to(roomy_env, out)
    dictionary = read_csv(out / "data-dictionary.csv")
    checked = 0
    for path in out.glob("*.csv"):
        if path.name == "data-dictionary.csv":
            continue
        units = {r["column"]: r for r in dictionary if r["file"] == path.name}
        rows = read_csv(path)
        for column, entry in units.items():
            if entry["unit"] == "ms":
                assert entry["type"] == "integer" and "Whole milliseconds" in entry["description"]
                assert all(re.fullmatch(r"-?\d+", r[column]) or r[column] == "" for r in rows), column
                checked += 1
            elif entry["unit"] == "s":
                assert "3 decimals" in entry["description"], column
                assert all(re.fullmatch(r"-?\d+\.\d{3}", r[column]) or r[column] == ""
                           for r in rows), (column, [r[column] for r in rows][:5])
                checked += 1
    assert checked >= 12
    trials = read_csv(out / "trials.csv")
    assert "2016" in {r["browser_play_ms"] for r in trials}
    assert "3.300" in {r["video_time_at_stop_s"] for r in trials}
    assert not any("99999" in r["browser_play_ms"] or "00000" in r["video_time_at_stop_s"]
                   for r in trials)


def test_statistics_match_the_libraries() -> None:
    """The intervals and corrections are scipy's / statsmodels' own (issue 16, item 11)."""
    from statsmodels.stats.multitest import multipletests
    from statsmodels.stats.proportion import proportion_confint

    for k, n in ((0, 5), (3, 7), (8, 10), (49, 50), (50, 50), (1, 1)):
        e = wilson(k, n)
        low, high = proportion_confint(k, n, alpha=0.05, method="wilson")
        assert (e.low, e.high) == pytest.approx((low, high), abs=1e-12)
    ps = [0.001, 0.2, 0.04, 0.03, 0.5]
    assert holm(ps) == pytest.approx(list(multipletests(ps, method="holm")[1]))
    assert holm([]) == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # equal answers (every confidence 4) are no precision loss
        same = t_interval([4.0, 4.0, 4.0])
        assert t_interval([0.7] * 9).sd == 0.0
    assert (same.low, same.high, same.sd) == (4.0, 4.0, 0.0)
