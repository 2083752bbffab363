"""Within-subject designs (issue 18, items 3 and 4): block orders from a balanced Latin square,
assigned as race-free as between-subjects conditions; blocks without a repeated episode; every
answer's condition and block, and the participant's order, in the exports; the GEE model of
repeated measures; and a study file's bad design values refused with the key named."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import select

from app.participant import journey as P
from app.participant.assignment import order_fill, order_of
from app.participant.blocks import order_rows
from app.researcher.exports import collect
from app.researcher.gee import gee_contrasts
from app.storage.db import Database
from app.storage.models import Participant, Stimulus, Trial, utcnow
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from tests.app.arrivals import consent_at_once
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person
from tests.app.researcher_client import export_csvs, sign_in
from tests.app.study_env import build_env, definition_error, write_study_file

FOUR = ("scripted_pd", "zheng", "naive", "ours")


@pytest.fixture(scope="module")
def four_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("within") / "set"
    write_fake_stimulus_set(root, FOUR, demos=1, trials=8, seconds=2.0, formats=("mp4",))
    return root


def within_file(path: Path, stimuli: Path, conditions: tuple[str, ...], cap: int = 100,
                **overrides: object) -> Path:
    names = ", ".join(f'"{c}"' for c in conditions)
    return write_study_file(path, stimuli, per_condition=cap, conditions=f"[{names}]",
                            design='"within"', trials=None, trials_per_block="2", **overrides)


@pytest.fixture
def within(tmp_path: Path, db_url: str, four_set: Path):  # noqa: ANN201
    made: list[Database] = []

    def make(conditions: tuple[str, ...], cap: int = 100) -> tuple[Database, StudyContext]:
        definition = load_study_definition(within_file(tmp_path / "w.toml", four_set, conditions,
                                                       cap))
        db = Database(db_url, pool_size=12, max_overflow=12)
        made.append(db)
        with db.write() as s:
            study = StudyContext.from_row(sync_study(s, definition, load_stimulus_set(four_set)))
        return db, study

    yield make
    for db in made:
        db.dispose()


def _arrive(db: Database, study: StudyContext) -> int:
    now = utcnow()
    with db.write() as s:
        participant, _ = P.start_direct(s, study, now)
        P.give_consent(s, study, participant, "v1", now)
        return participant.id


def _blocks(db: Database, pid: int) -> list[tuple[int, str, int, bool]]:
    """(block, algorithm, episode index, is_demo) of each planned trial, in the order shown."""
    with db.read() as s:
        return [(t.block, t.stimulus.condition.algorithm, t.stimulus.index, t.is_demo)
                for t in s.scalars(select(Trial).where(Trial.participant_id == pid)
                                   .order_by(Trial.position))]


# ----------------------------------------------------------------------------- the square

@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_order_rows_are_a_balanced_latin_square(n: int) -> None:
    rows = order_rows(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    copies = len(rows) // n
    for row in rows:
        assert sorted(row) == list(range(n))
    for position in range(n):  # every condition in every position equally often
        assert Counter(row[position] for row in rows) == {c: copies for c in range(n)}
    follows = Counter((row[i], row[i + 1]) for row in rows for i in range(n - 1))
    # Williams: every condition directly follows every other one equally often (carry-over).
    assert follows == {(a, b): copies for a in range(n) for b in range(n) if a != b}


# -------------------------------------------------------------------------- assignment

@pytest.mark.parametrize("conditions", [FOUR[:2], FOUR])
def test_eight_arrivals_fill_every_order_equally(within, conditions) -> None:  # noqa: ANN001
    db, study = within(conditions)
    n = len(conditions)
    ids = [_arrive(db, study) for _ in range(8)]
    with db.read() as s:
        rows = [s.get(Participant, i).order_row for i in ids]
        assert all(s.get(Participant, i).condition_id is None for i in ids)
        assert order_fill(s, study, utcnow()) == {r: 8 // n for r in range(n)}
    assert Counter(rows) == {r: 8 // n for r in range(n)}
    positions = Counter()
    for pid, row in zip(ids, rows, strict=True):
        plan = _blocks(db, pid)
        scored = [p for p in plan if not p[3]]
        seen_order = list(dict.fromkeys(algorithm for _, algorithm, _, _ in scored))
        assert seen_order == [a for _, a in order_of(study, row)]
        assert [b for b, *_ in scored] == [b for b in range(1, n + 1) for _ in range(2)]
        for block, algorithm, *_ in scored:
            positions[(block, algorithm)] += 1
        # The practice is the first block's condition's; block 0.
        assert [(b, a) for b, a, _, demo in plan if demo] == [(0, seen_order[0])]
    # Each condition in each position equally often: 8 participants x 2 videos / n conditions.
    assert positions == {(b, a): 2 * 8 // n for b in range(1, n + 1) for a in conditions}


def test_no_episode_twice_for_a_participant(within) -> None:  # noqa: ANN001
    db, study = within(FOUR)
    for _ in range(6):
        pid = _arrive(db, study)
        scored = [p for p in _blocks(db, pid) if not p[3]]
        indices = [index for _, _, index, _ in scored]
        assert len(scored) == study.scored_trials == 8
        # Trial i of every condition starts the same way, so an index is never reused across
        # blocks (which also means no stimulus is repeated).
        assert len(set(indices)) == len(indices)
        with db.read() as s:
            sids = s.scalars(select(Trial.stimulus_id).where(Trial.participant_id == pid)).all()
        assert len(set(sids)) == len(sids)


@pytest.mark.postgres
def test_concurrent_arrivals_keep_the_orders_balanced(tmp_path: Path, pg_url: str,
                                                      four_set: Path) -> None:
    from tests.app.scratch_db import empty_database

    empty_database(pg_url)
    definition = load_study_definition(within_file(tmp_path / "w.toml", four_set, FOUR, cap=8))
    db = Database(pg_url, pool_size=12, max_overflow=12)
    try:
        with db.write() as s:
            study = StudyContext.from_row(sync_study(s, definition, load_stimulus_set(four_set)))
        assert consent_at_once(db, study, 10) == ["assigned"] * 8 + ["full"] * 2
        with db.read() as s:
            assert order_fill(s, study, utcnow()) == {0: 2, 1: 2, 2: 2, 3: 2}
    finally:
        db.dispose()


# ------------------------------------------------------------------ exports, HTTP, resume

def test_exports_carry_condition_block_and_order(tmp_path: Path, db_url: str,
                                                 four_set: Path) -> None:
    env = build_env(tmp_path, db_url, four_set, conditions='["scripted_pd", "naive"]',
                    design='"within"', trials=None, trials_per_block="2")
    with env.client:
        people = [Person(env.client.app) for _ in range(3)]
        for i, person in enumerate(people):
            person.begin()
            state = person.trial().json()
            assert state["total"] == 1 + 4 and state["trial"]["blocks"] == 2
            assert state["trial"]["block"] == 0 and state["trial"]["of"] == 1
            answered = 0
            while True:
                state = person.trial().json()
                if state["trial"] is None:
                    break
                trial = state["trial"]
                if i == 2 and answered == 3:  # a reload in block 2 resumes at the same video
                    again = person.trial().json()["trial"]
                    assert again["token"] == trial["token"] and again["block"] == 2
                assert "leader" not in str(trial).lower()
                assert person.stop(trial["token"]).status_code == 200
                assert person.answer(trial["token"], 1).status_code == 200
                answered += 1
            assert person.questionnaire().status_code == 303
        researcher = env.client
        assert sign_in(researcher, "test-researcher-token").status_code == 303
        export = export_csvs(researcher, "trials.csv", "participants.csv", "summary.csv",
                             "repeated-measures.csv", "data-dictionary.csv", "condition-tests.csv")
        page = researcher.get("/researcher/studies/test-study")
        assert page.status_code == 200 and 'id="gee-table"' in page.text
        assert "scripted_pd &gt; naive" in page.text or "naive &gt; scripted_pd" in page.text
        home = researcher.get("/researcher")
        assert home.status_code == 200 and "within subjects: 2 blocks of 2" in home.text
        power = researcher.get("/researcher/api/studies/test-study/power")
        assert power.status_code == 200 and power.json()["plan"] is None
        assert "within subjects" in power.json()["message"]
    env.db.dispose()
    trials, parts = export["trials.csv"], export["participants.csv"]
    assert len(trials) == 3 * 5
    orders = {p["participant_id"]: p["condition_order"].split(">") for p in parts}
    assert {p["order_row"] for p in parts} == {"0", "1"} and all(p["condition"] == "" for p in parts)
    for pid, order in orders.items():
        mine = [t for t in trials if t["participant_id"] == pid]
        assert [t["block"] for t in mine] == ["0", "1", "1", "2", "2"]
        assert [t["condition"] for t in mine if t["block"] != "0"] == [order[0]] * 2 + [order[1]] * 2
        assert mine[0]["condition"] == order[0] and mine[0]["phase"] == "demo"
        assert len({t["stimulus_seed"] for t in mine if t["phase"] == "scored"}) == 4
    summary = {(r["sample"], r["condition"]): r for r in export["summary.csv"]}
    for condition in ("scripted_pd", "naive"):
        assert summary[("completed", condition)]["participants"] == "3"
        assert summary[("completed", condition)]["answers"] == "6"
    (gee,) = export["repeated-measures.csv"]
    assert gee["comparison"] == "naive vs scripted_pd" and gee["n_participants"] == "3"
    assert gee["n_answers"] == "12"
    described = {(r["file"], r["column"]) for r in export["data-dictionary.csv"]}
    assert {("repeated-measures.csv", "odds_ratio"), ("trials.csv", "block"),
            ("participants.csv", "condition_order")} <= described
    assert all("not computed" in r["note"] for r in export["condition-tests.csv"])


def test_between_study_has_block_one_and_no_gee(env) -> None:  # noqa: ANN001
    person = Person(env.client.app)
    person.begin()
    person.play_all()
    with env.db.read() as s:
        export = collect(s, env.study, "k", utcnow())
    assert export.repeated is None and "repeated-measures.csv" not in {t.name for t in export.tables()}
    assert [r["block"] for r in export.trials.dicts()] == [0, 1, 1]
    (row,) = export.participants.dicts()
    assert row["order_row"] is None and row["condition_order"] == row["condition"]
    assert sign_in(env.client, "test-researcher-token").status_code == 303
    missing = env.client.get("/researcher/studies/test-study/export/repeated-measures.csv")
    assert missing.status_code == 404 and "between subjects" in missing.text


# ----------------------------------------------------------------------------- the GEE

def test_gee_rows_equal_statsmodels_own_fit() -> None:
    import numpy as np
    import pandas as pd
    import statsmodels.api as sm
    import statsmodels.formula.api as smf

    rng = np.random.default_rng(3)
    conditions = ["scripted_pd", "naive", "ours"]
    rows = []
    for person in range(30):
        skill = rng.normal(0, 0.8)
        for k, name in enumerate(conditions):
            for _ in range(6):
                p = 1 / (1 + np.exp(-(0.2 + skill - 0.6 * k)))
                rows.append((f"p{person:02d}", name, bool(rng.random() < p)))
    got = {c.comparison: c for c in gee_contrasts(rows, conditions)}
    frame = pd.DataFrame(rows, columns=["participant", "condition", "correct"])
    frame["correct"] = frame["correct"].astype(float)
    fit = smf.gee("correct ~ C(condition, Treatment(reference='scripted_pd'))", "participant",
                  frame, family=sm.families.Binomial(),
                  cov_struct=sm.cov_struct.Exchangeable()).fit()
    ci = fit.conf_int()
    for name in ("naive", "ours"):
        term = f"C(condition, Treatment(reference='scripted_pd'))[T.{name}]"
        row = got[f"{name} vs scripted_pd"]
        assert row.estimate == pytest.approx(fit.params[term], rel=1e-9)
        assert row.std_error == pytest.approx(fit.bse[term], rel=1e-9)
        assert row.odds_ratio == pytest.approx(np.exp(fit.params[term]), rel=1e-9)
        assert row.or_low == pytest.approx(np.exp(ci.loc[term, 0]), rel=1e-9)
        assert row.or_high == pytest.approx(np.exp(ci.loc[term, 1]), rel=1e-9)
        assert row.p_value == pytest.approx(fit.pvalues[term], rel=1e-9)
        assert row.n_participants == 30 and row.n_answers == len(rows)
    # The pair without the reference: the difference of the two coefficients.
    naive = "C(condition, Treatment(reference='scripted_pd'))[T.naive]"
    ours = "C(condition, Treatment(reference='scripted_pd'))[T.ours]"
    pair = got["ours vs naive"]
    assert pair.estimate == pytest.approx(fit.params[ours] - fit.params[naive], rel=1e-9)
    vector = np.zeros(len(fit.params))
    vector[list(fit.params.index).index(ours)] = 1.0
    vector[list(fit.params.index).index(naive)] = -1.0
    contrast = fit.t_test(vector[None, :])
    assert pair.p_value == pytest.approx(float(np.squeeze(contrast.pvalue)), rel=1e-9)
    assert pair.std_error == pytest.approx(float(np.squeeze(contrast.sd)), rel=1e-9)
    assert got["ours vs scripted_pd"].odds_ratio < 1  # the planted effect is found


def test_gee_says_why_it_cannot_be_fitted() -> None:
    (one,) = gee_contrasts([("a", "x", True), ("a", "y", False)], ["x", "y"])
    assert one.estimate is None and "two completed participants" in one.note
    (same,) = gee_contrasts([("a", "x", True), ("b", "y", True)], ["x", "y"])
    assert same.estimate is None and "every answer is correct" in same.note


# ------------------------------------------------------------------- bad study files

@pytest.mark.parametrize(("overrides", "key", "phrase"), [
    ({"design": '"mixed"'}, "design", "'between' or 'within'"),
    ({"design": '"within"', "trials": None}, "trials_per_block", "needs the number"),
    ({"trials_per_block": "2"}, "trials_per_block", "only a within-subjects"),
    ({"design": '"within"', "trials_per_block": "2"}, "trials", "sets trials_per_block"),
    ({"design": '"within"', "trials": None, "trials_per_block": "0"}, "trials_per_block",
     "greater than or equal to 1"),
    ({"design": '"within"', "trials": None, "trials_per_block": "2", "conditions": '["naive"]'},
     "design", "at least two conditions"),
    ({"design": '"within"', "trials": None, "trials_per_block": "2", "pool": "3"}, "pool",
     "trials_per_block x conditions = 4"),
])
def test_bad_design_values_name_the_key(tmp_path: Path, four_set: Path, overrides: dict,
                                        key: str, phrase: str) -> None:
    path = write_study_file(tmp_path / "bad.toml", four_set, **overrides)
    message = definition_error(path)
    assert key in message and phrase in message, message
    assert str(path) in message


def test_sync_refuses_a_set_too_small_for_the_blocks(tmp_path: Path, sqlite_url: str,
                                                     fake_set: Path) -> None:
    # fake_set has 2 trial videos per condition; 2 blocks of 2 need 4 different episodes.
    definition = load_study_definition(within_file(tmp_path / "w.toml", fake_set,
                                                   ("scripted_pd", "naive")))
    db = Database(sqlite_url)
    try:
        with db.write() as s, pytest.raises(ValueError, match="trials_per_block x conditions"):
            sync_study(s, definition, load_stimulus_set(fake_set))
    finally:
        db.dispose()


def test_landing_counts_put_every_participant_in_every_condition(within) -> None:  # noqa: ANN001
    from app.researcher.counts import study_counts

    db, study = within(FOUR[:2])
    for _ in range(3):
        _arrive(db, study)
    with db.write() as s:
        P.start_direct(s, study, utcnow())  # entered, not consented
    with db.read() as s:
        counts = study_counts(s, study, utcnow())
    assert counts.not_consented == 1
    assert [(c.algorithm, c.in_progress, c.answers) for c in counts.conditions] == [
        ("scripted_pd", 3, 0), ("zheng", 3, 0)]


def test_within_stimuli_rows_are_the_pool(within) -> None:  # noqa: ANN001
    db, study = within(FOUR[:2])
    with db.read() as s:
        counts = Counter(s.scalars(select(Stimulus.role).where(Stimulus.study_id == study.id)))
    assert counts == {"demo": 2, "trial": 8}  # 2 blocks x 2 per condition, 2 conditions
