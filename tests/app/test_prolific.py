"""``leaderid prolific …`` against a local fake of Prolific's API served over real HTTP
(``tests.app.fake_prolific``): the draft's payload, refusals (a bad token, a bad reward) that
record nothing, the client's retries, and a whole study -- Prolific entry links on the site,
review, approve, bonus, pay, pay again -- with crashes injected between the bonus batch's steps."""

from __future__ import annotations

import csv
import re
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import pytest
from sqlalchemy import select

from app.cli import main
from app.participant.scoring import paid_scores
from app.researcher.exports import collect
from app.researcher.ledger import Owed, record_batch
from app.researcher.prolific import api as api_module
from app.researcher.prolific import bonus as bonus_module
from app.researcher.prolific.api import ProlificAPI, ProlificError
from app.security import pseudonym
from app.settings import get_settings
from app.storage.models import BonusBatch, BonusPayment, Participant, Study, WorkerIdentity, utcnow
from tests.app.fake_prolific import TOKEN, FakeProlific, fake_prolific
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person, leaders, wrong_label
from tests.app.researcher_client import signed_in
from tests.app.study_env import Env, env_for_file, write_study_file

PUBLIC = "https://study.example.org"
SCORE = re.compile(r"You scored <strong>(\d+)</strong>")


@pytest.fixture(scope="module")
def catch_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("prolific") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=3, seconds=2.0,
                            formats=("mp4",), catch=2)
    return root


@pytest.fixture
def fake() -> Iterator[FakeProlific]:
    with fake_prolific() as served:
        yield served


def open_site(tmp_path: Path, url: str, stimuli: Path, fake: FakeProlific,
              monkeypatch: pytest.MonkeyPatch, per_condition: int = 3, replace_excluded: bool = False) -> Env:
    """The test study (two catch trials, one failed excludes) on ``url``, the commands' settings
    pointing at it and at the fake API."""
    path = write_study_file(tmp_path / "study.toml", stimuli, per_condition=per_condition,
                            trials="3", catch_trials="2", exclude_if_catch_failed="1")
    if replace_excluded:
        text = path.read_text().replace("active_minutes = 30", "active_minutes = 30\nreplace_excluded = true")
        path.write_text(text)
    env = env_for_file(tmp_path, url, path, stimuli)
    for key, value in {"LEADERID_DATA_DIR": str(env.settings.data_dir), "DATABASE_URL": url,
                       "LEADERID_SECRET_KEY": "test-secret-key", "LEADERID_PUBLIC_URL": PUBLIC,
                       "PROLIFIC_TOKEN": TOKEN, "LEADERID_PROLIFIC_API_URL": fake.base_url}.items():
        monkeypatch.setenv(key, value)
    monkeypatch.chdir(tmp_path)
    get_settings.cache_clear()
    return env


@pytest.fixture
def site(tmp_path: Path, db_url: str, catch_set: Path, fake: FakeProlific,
         monkeypatch: pytest.MonkeyPatch) -> Iterator[Env]:
    env = open_site(tmp_path, db_url, catch_set, fake, monkeypatch)
    with env.client:
        yield env
    get_settings.cache_clear()
    env.db.dispose()


def run(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    code = main(["prolific", *args, "--study", "test-study"])
    out = capsys.readouterr()
    return code, out.out, out.err


def linked(env: Env) -> str | None:
    with env.db.read() as session:
        return session.scalar(select(Study.prolific_study_id))


def take_part(env: Env, fake: FakeProlific, study_id: str, fail_catch: bool = False) -> tuple[str, int]:
    """A Prolific participant through the whole study on the site, back on Prolific with the code
    the end page gave; returns (submission id, the score the end page showed)."""
    sub = fake.join(study_id)
    person = Person(env.client.app)
    entry = person.get("", PROLIFIC_PID=sub["participant_id"], STUDY_ID=study_id, SESSION_ID=sub["id"])
    assert entry.status_code == 303
    assert person.consent().status_code == 303
    assert person.pass_check().status_code == 303
    person.page_csrf("/task")
    known = leaders(env)
    while (trial := person.trial().json()["trial"]) is not None:
        leader, role = known[trial["token"]]
        assert person.stop(trial["token"], 0.7).status_code == 200
        choice = wrong_label(leader) if fail_catch and role == "catch" else leader
        assert person.answer(trial["token"], choice, video_time=0.7).status_code == 200
    assert person.questionnaire().status_code == 303
    done = person.follow("/done").text
    code = re.search(r"submissions/complete\?cc=([A-Za-z0-9_-]+)", done).group(1)
    fake.finish(sub["id"], code)
    return sub["id"], int(SCORE.search(done).group(1))


def test_create_sends_the_draft_and_keeps_its_id(site: Env, fake: FakeProlific, capsys) -> None:  # noqa: ANN001
    code, out, _ = run(capsys, "create", "--reward", "300", "--minutes", "20", "--dry-run")
    assert code == 0 and fake.created == [] and linked(site) is None
    assert '"external_study_url"' in out
    assert run(capsys, "create", "--reward", "300", "--minutes", "20")[0] == 0
    sent = fake.created[0]
    assert sent["external_study_url"] == (f"{PUBLIC}/study/test-study?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}"
                                          f"&STUDY_ID={{{{%STUDY_ID%}}}}&SESSION_ID={{{{%SESSION_ID%}}}}")
    assert sent["prolific_id_option"] == "url_parameters"
    assert sent["completion_codes"] == [{"code": "PROCODE1", "code_type": "COMPLETED",
                                         "actions": [{"action": "MANUALLY_REVIEW"}]}]
    assert sent["total_available_places"] == 3 * 2  # participants per condition × conditions
    assert (sent["reward"], sent["estimated_completion_time"]) == (300, 20)
    assert sent["device_compatibility"] == ["desktop"]
    assert sent["name"] == "Test study"
    assert linked(site) in fake.studies
    # A second draft for the same study is refused before anything is sent.
    code, _, err = run(capsys, "create", "--reward", "300", "--minutes", "20")
    assert code == 2 and "already has the Prolific study" in err and len(fake.created) == 1
    # --places wins; transitions follow Prolific's rules and say the API's words when refused.
    assert run(capsys, "publish")[0] == 0 and fake.studies[linked(site)]["status"] == "ACTIVE"
    assert run(capsys, "pause")[0] == 0 and fake.studies[linked(site)]["status"] == "PAUSED"
    code, _, err = run(capsys, "pause")
    assert code == 2 and "cannot PAUSE" in err
    assert run(capsys, "resume")[0] == 0 and run(capsys, "stop")[0] == 0
    assert fake.studies[linked(site)]["status"] == "COMPLETED"


def test_bad_token_and_bad_reward_record_nothing(site: Env, fake: FakeProlific, capsys,  # noqa: ANN001
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    code, _, err = run(capsys, "create", "--reward", "50", "--minutes", "20")  # 1.50 per hour
    assert code == 2
    assert "reward: The reward per hour must be at least 6.00" in err and "(400)" in err
    assert linked(site) is None
    code, _, err = run(capsys, "create", "--reward", "0", "--minutes", "20")
    assert code == 2 and "in cents" in err and len(fake.created) == 1  # refused here, never sent
    monkeypatch.setenv("PROLIFIC_TOKEN", "not-the-token")
    get_settings.cache_clear()
    code, _, err = run(capsys, "create", "--reward", "300", "--minutes", "20")
    assert code == 2 and "refused the token (401" in err and "PROLIFIC_TOKEN" in err
    assert linked(site) is None and fake.studies == {}
    monkeypatch.delenv("PROLIFIC_TOKEN")
    get_settings.cache_clear()
    code, _, err = run(capsys, "status")
    assert code == 2 and "PROLIFIC_TOKEN is not set" in err


def test_client_retries_429_and_5xx_but_never_a_payment(fake: FakeProlific) -> None:
    waits: list[float] = []
    client = ProlificAPI(TOKEN, fake.base_url, backoff_s=0.5, sleep=waits.append)
    fake.throttle = [3]
    assert client.submission_counts("S1") == {}
    assert waits == [3.0]
    fake.fail_next = [503, 502]
    assert client.submission_counts("S1") == {}
    assert waits == [3.0, 0.5, 1.0]
    fake.throttle = [1] * 5
    with pytest.raises(ProlificError, match="rate limit"):
        client.submission_counts("S1")
    fake.throttle = []
    before = len(fake.requests)
    fake.fail_next = [500]
    with pytest.raises(ProlificError, match=r"\(500\)"):
        client.pay_bonus("B1")
    assert len(fake.requests) == before + 1  # a payment is never sent twice
    with pytest.raises(ProlificError, match=r"\(400\).*study: A study id is required"):
        client.request("GET", "/api/v1/submissions/")
    assert len(fake.requests) == before + 2  # a 4xx stops at once


def batches(env: Env) -> list[tuple[str, str | None, list[tuple[str, int, bool]]]]:
    with env.db.read() as session:
        rows = session.scalars(select(BonusBatch).order_by(BonusBatch.id)).all()
        return [(b.state, b.external_id, [(p.recipient, p.amount_cents, p.paid_at is not None)
                                          for p in b.payments]) for b in rows]


def recruited(site: Env, fake: FakeProlific, capsys) -> tuple[str, dict[str, int], str, str]:  # noqa: ANN001
    """The study published and taken: two good participants, one who fails a catch trial, one who
    returns, one who claims to be done without data; many more who only joined (pages)."""
    assert run(capsys, "create", "--reward", "300", "--minutes", "20")[0] == 0
    assert run(capsys, "publish")[0] == 0
    study_id = linked(site)
    good = dict(take_part(site, fake, study_id) for _ in range(2))
    failed, _ = take_part(site, fake, study_id, fail_catch=True)
    fake.set_status(fake.join(study_id)["id"], "RETURNED")
    liar = fake.join(study_id)
    fake.finish(liar["id"], "PROCODE1")
    return study_id, good, failed, liar["id"]


def test_whole_study_review_approve_bonus_pay_twice(site: Env, fake: FakeProlific, capsys,  # noqa: ANN001
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(api_module, "PAGE_SIZE", 2)  # five submissions: three pages
    study_id, good, failed, liar = recruited(site, fake, capsys)
    fake.throttle = [0]  # the first request is rate-limited: the command waits and tries again
    code, out, _ = run(capsys, "review")
    assert code == 0 and fake.requests.count(("GET", "/api/v1/submissions/")) == 3 + 1
    with open(Path("test-study-prolific-review.csv"), newline="") as handle:
        verdicts = {r["recipient"]: r["verdict"] for r in csv.DictReader(handle)}
    assert {verdicts[s] for s in good} == {"ready to approve"}
    assert verdicts[failed] == "may be rejected (FAILED_CHECK)"
    assert verdicts[liar] == "no completed session on the site"
    assert "returned" in verdicts.values() and len(verdicts) == 5
    assert fake.submissions[failed]["status"] == "AWAITING REVIEW"  # nothing rejected unasked
    code, _, err = run(capsys, "review", "--reject-failed-checks", "--message", "too short")
    assert code == 2 and "at least 100 characters" in err
    assert fake.submissions[failed]["status"] == "AWAITING REVIEW"

    # approve: a dry run first, then --pay approves exactly the reconciled two.
    code, out, _ = run(capsys, "approve")
    assert "dry run" in out and all(fake.submissions[s]["status"] == "AWAITING REVIEW" for s in good)
    assert run(capsys, "approve", "--pay")[0] == 0
    assert {s: fake.submissions[s]["status"] for s in good} == {s: "APPROVED" for s in good}
    assert fake.submissions[failed]["status"] == fake.submissions[liar]["status"] == "AWAITING REVIEW"
    with site.db.read() as session:
        statuses = dict(session.execute(select(WorkerIdentity.prolific_session_id,
                                               WorkerIdentity.platform_status)).all())
    assert {statuses[s] for s in good} == {"APPROVED"}

    # The paid score: what the end page showed is what the ledger pays by.
    with site.db.read() as session:
        pks = dict(session.execute(select(WorkerIdentity.prolific_session_id,
                                          WorkerIdentity.participant_id)).all())
        scores = paid_scores(session, [pks[s] for s in good])
    assert {s: scores[pks[s]] for s in good} == good
    with site.db.read() as session:
        export = collect(session, site.study, "test-secret-key", utcnow())
        by_pk = {pseudonym("test-secret-key", p.public_id): p.id
                 for p in session.scalars(select(Participant))}
    in_csv = {by_pk[r["participant_id"]]: r["paid_score"] for r in export.participants.dicts()}
    assert {s: in_csv[pks[s]] for s in good} == good  # participants.csv paid_score = end page
    expected = {s: score for s, score in good.items() if score > 0}  # 1 cent per point

    code, out, _ = run(capsys, "bonus", "--per-point", "0.01")
    assert "dry run" in out and fake.bulk_bonuses == {} and batches(site) == []
    for s, score in expected.items():
        assert f"{s},{score / 100:.2f}" in out
    assert run(capsys, "bonus", "--per-point", "0.01", "--pay")[0] == 0
    assert fake.paid_to() == expected and len(fake.pay_calls) == 1
    [(state, external, payments)] = batches(site)
    assert state == "paid" and external == fake.pay_calls[0]
    assert sorted(payments) == sorted((s, c, True) for s, c in expected.items())
    # Pay again: nothing more is paid, nothing new recorded.
    code, out, _ = run(capsys, "bonus", "--per-point", "0.01", "--pay")
    assert code == 0 and "paid 0 new bonus(es)" in out
    assert fake.paid_to() == expected and len(fake.pay_calls) == 1 and len(batches(site)) == 1
    # participants.csv says what was paid to whom (from the ledger, under the pseudonym).
    with site.db.read() as session:
        rows = {by_pk[r["participant_id"]]: r for r in collect(
            session, site.study, "test-secret-key", utcnow()).participants.dicts()}
    for s, c in expected.items():
        assert (rows[pks[s]]["bonus_paid"], rows[pks[s]]["bonus_unpaid"]) == (c / 100, 0.0)
    assert rows[pks[failed]]["bonus_paid"] == 0.0
    # The database itself refuses a second bonus of the round for someone (two runs racing).
    twice = [Owed(next(iter(expected)), None, None, Decimal("1.00"))]
    with pytest.raises(ValueError, match="at the same moment; nothing was paid"):
        record_batch(site.db, site.study, "prolific", "score", twice)

    # status: Prolific's counts beside the site's; the long rejection message rejects the one.
    code, out, _ = run(capsys, "status")
    assert "Prolific APPROVED" in out and "site     excluded           1" in out
    # The monitor's recruitment panel shows what the commands fetched and paid.
    page = signed_in(site.client.app).get("/researcher/studies/test-study").text
    panel = page[page.index('id="recruitment-prolific"'):]
    assert '<span id="places-prolific">6</span>' in panel
    assert '<span id="approved-prolific">2</span>' in panel
    paid = sum(expected.values())
    assert f'<span id="bonuses-paid-prolific">{paid // 100}.{paid % 100:02d}</span> to {len(expected)}' in panel
    assert panel.count("<td>APPROVED</td>") == 2 and "AWAITING REVIEW" in panel
    message = "Your answers failed the attention checks of this study, " * 3
    assert run(capsys, "review", "--reject-failed-checks", "--message", message)[0] == 0
    assert fake.submissions[failed]["status"] == "REJECTED"
    with site.db.read() as session:
        assert session.scalar(select(WorkerIdentity.platform_status).where(
            WorkerIdentity.prolific_session_id == failed)) == "REJECTED"


class Crash(BaseException):
    """The process dying at a point of the bonus run (not an error leaderid could catch)."""


@pytest.mark.parametrize("point", ["recorded", "created", "pay-sent", "paying"])
def test_a_crash_between_steps_never_pays_twice(site: Env, fake: FakeProlific, capsys,  # noqa: ANN001
                                                monkeypatch: pytest.MonkeyPatch, point: str) -> None:
    _, good, _, _ = recruited(site, fake, capsys)
    assert run(capsys, "approve", "--pay")[0] == 0
    expected = {s: score for s, score in good.items() if score > 0}

    def die(where: str) -> None:
        if where == point:
            raise Crash(where)

    monkeypatch.setattr(bonus_module, "_reached", die)
    with pytest.raises(Crash):
        run(capsys, "bonus", "--per-point", "0.01", "--pay")
    monkeypatch.setattr(bonus_module, "_reached", lambda where: None)
    code, out, _ = run(capsys, "bonus", "--per-point", "0.01", "--pay")
    assert code == 0 and "paid 0 new bonus(es)" in out
    assert len(batches(site)) == 1  # the recorded batch was finished, no second one made
    assert len(fake.bulk_bonuses) == 1
    if point == "paying":
        # Marked paying, but the pay request never left: leaderid cannot tell that from a lost
        # answer, so it never sends it again and says so.
        assert fake.pay_calls == [] and batches(site)[0][0] == "paying"
        assert "never sent again" in out
        return
    assert len(fake.pay_calls) == 1 and fake.paid_to() == expected
    assert batches(site)[0][0] == "paid"
    with site.db.read() as session:
        assert session.scalar(select(BonusPayment.id).where(BonusPayment.paid_at.is_(None))) is None


@pytest.mark.parametrize("replace_excluded", [False, True])
def test_replace_excluded_frees_the_place_and_status_says_what_to_add(
        tmp_path: Path, sqlite_url: str, catch_set: Path, fake: FakeProlific, capsys,  # noqa: ANN001
        monkeypatch: pytest.MonkeyPatch, replace_excluded: bool) -> None:
    env = open_site(tmp_path, sqlite_url, catch_set, fake, monkeypatch, per_condition=1,
                    replace_excluded=replace_excluded)
    with env.client:
        assert run(capsys, "create", "--reward", "300", "--minutes", "20")[0] == 0
        study_id = linked(env)
        assert fake.studies[study_id]["total_available_places"] == 2
        take_part(env, fake, study_id, fail_catch=True)  # excluded by the catch-trial rule
        take_part(env, fake, study_id)
        code, out, _ = run(capsys, "status")
        assert "site     excluded           1" in out
        if replace_excluded:
            # Target 2 kept, 1 kept, both places taken: one more place is needed.
            assert "add 1 place(s) on Prolific" in out
        else:
            assert "replace_excluded" not in out
        # A third participant: a place only when the excluded one does not fill their condition.
        if replace_excluded:
            take_part(env, fake, study_id)
            code, out, _ = run(capsys, "status")
            assert "no places to add" in out
        else:
            sub = fake.join(study_id)
            entry = Person(env.client.app).get("", PROLIFIC_PID=sub["participant_id"],
                                               STUDY_ID=study_id, SESSION_ID=sub["id"])
            assert entry.status_code == 409 and "all the participants it needs" in entry.text
    get_settings.cache_clear()
    env.db.dispose()
