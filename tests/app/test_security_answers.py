"""Finding 3 of issue 19, answers that travel between sessions: a study can draw each participant's
scored videos from a larger pool per condition (``pool = N``), and ``participants.csv`` flags a
participant whose answers came before the video could show anything yet are right far more often
than guessing allows (what a participant handed another's answer list does)."""

from __future__ import annotations

import csv
import io
import itertools
import sys
import types
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import select

from app.researcher.exports import collect
from app.researcher.records import binomial_tail
from app.researcher.tables import data_dictionary
from app.storage.models import Participant, Stimulus, Trial, utcnow
from app.study.definition import load_study_definition
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person
from tests.app.research_env import roomy
from tests.app.study_env import Env, write_study_file


@pytest.fixture(scope="module")
def big_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("pool") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=8, seconds=2.0,
                            share_media=True)
    return root


@pytest.fixture
def pool_env(tmp_path: Path, db_url: str, big_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, db_url, big_set, trials="4", pool="8") as built:
        yield built


def _leader_of(env: Env, token: str) -> int:
    with env.db.read() as s:
        return s.scalar(select(Stimulus.leader_label).join(Trial, Trial.stimulus_id == Stimulus.id)
                        .where(Trial.token == token))


def _plan(env: Env, public_id: str) -> list[str]:
    with env.db.read() as s:
        return list(s.scalars(select(Stimulus.stimulus_key).join(Trial, Trial.stimulus_id == Stimulus.id)
                              .join(Participant, Participant.id == Trial.participant_id)
                              .where(Participant.public_id == public_id, ~Trial.is_demo)))


def test_each_participant_gets_trials_from_the_pool(pool_env: Env) -> None:
    env = pool_env
    with env.db.read() as s:
        per_condition = {cid: s.scalars(select(Stimulus).where(Stimulus.condition_id == cid,
                                                               Stimulus.role == "trial")).all()
                         for cid, _ in env.study.conditions}
    assert all(len(v) == 8 for v in per_condition.values())  # the whole pool is in the study
    people = [Person(env.client.app) for _ in range(12)]
    plans: dict[int, list[list[str]]] = {}
    for person in people:
        person.begin()
        with env.db.read() as s:
            mine = s.scalars(select(Participant).order_by(Participant.id.desc())).first()
        plan = _plan(env, mine.public_id)
        assert len(plan) == 4 and len(set(plan)) == 4  # 4 scored videos, none twice
        pool_keys = {st.stimulus_key for st in per_condition[mine.condition_id]}
        assert set(plan) <= pool_keys
        plans.setdefault(mine.condition_id, []).append(plan)
    for found in plans.values():
        assert len(found) == 6
        # Participants of one condition do not all see the same videos, and the pool gets used.
        assert len({frozenset(p) for p in found}) > 1
        assert len(set().union(*found)) > 4
    # The participant plays 1 demo + 4 scored videos, as the study says.
    results = people[0].play_all()
    assert len(results) == env.study.total_trials == 5


def test_pool_must_hold_the_trials(tmp_path: Path, big_set: Path) -> None:
    with pytest.raises(ValueError, match="pool = 3 is smaller than trials = 4"):
        load_study_definition(write_study_file(tmp_path / "a.toml", big_set, trials="4", pool="3"))
    from app.storage.db import Database
    from app.storage.migrate import upgrade
    from app.study.stimulus_set import load_stimulus_set
    from app.study.store import sync_study

    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade(url)
    db = Database(url)
    too_big = load_study_definition(write_study_file(tmp_path / "b.toml", big_set, trials="4",
                                                     pool="9"))
    with db.write() as s, pytest.raises(ValueError, match=r"8 trial videos.*needs 1 and 9 \(pool\)"):
        sync_study(s, too_big, load_stimulus_set(big_set))
    db.dispose()


def test_serve_builds_the_whole_pool(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    from app.server import ensure_stimuli
    from tests.app.study_env import make_settings

    calls = []

    def build_stimulus_set(out_dir, algorithms, **kw):  # noqa: ANN001, ANN202
        calls.append(kw)
        return write_fake_stimulus_set(Path(out_dir), tuple(algorithms), demos=kw["demos"],
                                       trials=kw["trials"], seconds=kw["seconds"])

    monkeypatch.setitem(sys.modules, "training.render.stimuli",
                        types.SimpleNamespace(build_stimulus_set=build_stimulus_set))
    study_file = write_study_file(tmp_path / "s.toml", tmp_path, trials="2", pool="5")
    study_file.write_text(study_file.read_text().replace(f'stimuli = "{tmp_path}"\n', "")
                          + '\n[video]\nseconds = 2.0\nfps = 10\nsize = 64\n')
    settings = make_settings(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite3'}", study_file)
    stimuli = ensure_stimuli(load_study_definition(study_file), settings, progress=False)
    assert calls[0]["trials"] == 5 and len(stimuli.of("naive", "trial")) == 5


# ------------------------------------------------------------------------------------ the flags

class Clock:
    """The site's clock, moved on by ``step`` at every reading (a participant who takes time)."""

    def __init__(self, step_s: float) -> None:
        self.now = utcnow()
        self.step = timedelta(seconds=step_s)

    def __call__(self):  # noqa: ANN204
        self.now += self.step
        return self.now


def _play(env: Env, person: Person, *, correct: bool, video_time: float | None) -> None:
    for n in itertools.count():
        state = person.trial().json()
        if state["trial"] is None:
            return
        trial = state["trial"]
        leader = _leader_of(env, trial["token"])
        choice = leader if correct else [x for x in trial["labels"] if x != leader][n % 5]
        if video_time is not None:
            assert person.stop(trial["token"], video_time).status_code == 200
        assert person.answer(trial["token"], choice, video_time=video_time).status_code == 200


def _participants_csv(env: Env) -> dict[str, dict[str, str]]:
    from app.researcher.tables import table_csv

    with env.db.read() as session:
        export = collect(session, env.study, env.settings.secret(), utcnow())
        dictionary = {(r[0], r[1]) for r in data_dictionary(export.tables()).rows}
    assert {("participants.csv", c) for c in ("blind_answers", "blind_correct", "blind_p_value",
                                              "flagged", "flag_reason")} <= dictionary
    rows = csv.DictReader(io.StringIO(table_csv(export.participants)))
    return {r["participant_id"]: r for r in rows}


def _pid(env: Env, person: Person) -> str:
    import re

    from app.security import pseudonym

    public_id = re.search(r'"public_id": "(\w+)"', person.follow("/task").text).group(1)
    return pseudonym(env.settings.secret(), public_id)


def test_a_right_answer_list_used_before_the_video_shows_anything_is_flagged(
        tmp_path: Path, sqlite_url: str, big_set: Path, monkeypatch) -> None:  # noqa: ANN001
    with roomy(tmp_path, sqlite_url, big_set, trials="8") as env:
        site = env.client.app.state.site
        people: dict[str, str] = {}

        def run(name: str, step_s: float, **how: object) -> None:
            monkeypatch.setattr(site, "now", Clock(step_s))
            person = Person(env.client.app)
            person.begin()
            people[name] = _pid(env, person)
            _play(env, person, **how)
            assert person.questionnaire().status_code == 303

        # Handed another's answers: scripted, right at once (the server's clock says so) ...
        run("script", 0.01, correct=True, video_time=0.0)
        # ... or through the page, stopping the video as it starts (its own report says so).
        run("page", 0.4, correct=True, video_time=0.1)
        # Honest: a quick and able viewer, right every time after 1.2 s of video.
        run("able", 0.4, correct=True, video_time=1.2)
        # Honest: one who guesses at once (and is wrong as guesses mostly are).
        run("guess", 0.01, correct=False, video_time=0.0)
        # Honest: one who lets every video run out.
        run("patient", 0.4, correct=True, video_time=None)
        rows = _participants_csv(env)
        got = {name: rows[pid] for name, pid in people.items()}
    for name in ("script", "page"):
        assert got[name]["flagged"] == "1" and got[name]["flag_reason"] == "correct_before_video"
        assert (got[name]["blind_answers"], got[name]["blind_correct"]) == ("8", "8")
        assert float(got[name]["blind_p_value"]) == pytest.approx((1 / 6) ** 8)
        assert got[name]["accuracy"] == "1.0"
    for name in ("able", "guess", "patient"):
        assert got[name]["flagged"] == "0" and got[name]["flag_reason"] == ""
    assert got["able"]["blind_answers"] == "0" and got["able"]["blind_p_value"] == ""
    assert got["patient"]["blind_answers"] == "0"
    assert (got["guess"]["blind_answers"], got["guess"]["blind_correct"]) == ("8", "0")
    assert got["guess"]["blind_p_value"] == "1.0"


def test_binomial_tail() -> None:
    from scipy import stats

    for k, n, p in ((0, 5, 0.2), (3, 5, 1 / 6), (8, 8, 1 / 6), (4, 50, 1 / 6), (20, 50, 1 / 6)):
        assert binomial_tail(k, n, p) == pytest.approx(stats.binom.sf(k - 1, n, p), rel=1e-9)
