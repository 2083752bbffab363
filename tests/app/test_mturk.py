"""MTurk requests, checked with botocore's Stubber (no network): what is sent is what the API expects."""

from __future__ import annotations

import random
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from datetime import UTC, datetime
from decimal import Decimal
from pathlib import Path
from typing import Any

import boto3
import pytest
from botocore.stub import ANY, Stubber
from sqlalchemy import select

from app.cli import main
from app.researcher import mturk, mturk_hit
from app.settings import get_settings
from app.storage.models import Participant, WorkerIdentity
from tests.app.flow import Person
from tests.app.research_env import play, roomy
from tests.app.study_env import Env

URL = "https://study.example.org/study/test-study"
NS = "{" + mturk_hit.EXTERNAL_QUESTION_SCHEMA + "}"
NOW = datetime(2024, 5, 1, 12, 0, tzinfo=UTC)


@pytest.fixture
def roomy_env(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, sqlite_url, fake_set) as built:
        yield built


def client() -> Any:
    return boto3.client("mturk", region_name="us-east-1", endpoint_url=mturk.SANDBOX_ENDPOINT,
                        aws_access_key_id="testing", aws_secret_access_key="testing")


def captured(c: Any, operation: str) -> list[dict]:
    """Parameters of every ``operation`` call the client makes (after validation)."""
    seen: list[dict] = []
    c.meta.events.register(f"provide-client-params.mturk.{operation}",
                           lambda params, **_: seen.append(dict(params)))
    return seen


def spec(**kw: Any) -> mturk_hit.HitSpec:
    base = dict(url=URL, reward=Decimal("5.00"), assignments=9, title="Who leads?",
                description="Watch videos, guess the leader.")
    return mturk_hit.HitSpec(**{**base, **kw})


def hit(annotation: str = "leaderid:test-study:1", hit_id: str = "HIT0000000000000000000001") -> dict:
    return {"HITId": hit_id, "HITGroupId": "GROUP00000000000000000001", "RequesterAnnotation": annotation,
            "HITStatus": "Assignable", "MaxAssignments": 9, "NumberOfAssignmentsAvailable": 9,
            "NumberOfAssignmentsPending": 0, "NumberOfAssignmentsCompleted": 0, "CreationTime": NOW}


def stub_qualification(stub: Stubber, slug: str = "test-study", exists: bool = False) -> str:
    name = mturk_hit.repeat_qualification_name(slug)
    qid = "QUAL" + slug.upper().replace("-", "")[:20]
    stub.add_response("list_qualification_types",
                      {"NumResults": 1 if exists else 0,
                       "QualificationTypes": [{"QualificationTypeId": qid, "Name": name}] if exists else []},
                      {"Query": name, "MustBeRequestable": False, "MustBeOwnedByCaller": True,
                       "MaxResults": 100})
    if not exists:
        stub.add_response("create_qualification_type",
                          {"QualificationType": {"QualificationTypeId": qid, "Name": name}},
                          {"Name": name, "Keywords": "leaderid", "Description": ANY,
                           "QualificationTypeStatus": "Active"})
    return qid


def test_create_hit_request(sqlite_env: Env) -> None:
    c = client()
    sent = captured(c, "CreateHIT")
    with Stubber(c) as stub:
        stub.add_response("list_hits", {"NumResults": 0, "HITs": []}, {"MaxResults": 100})
        qid = stub_qualification(stub)
        stub.add_response("create_hit", {"HIT": hit()}, {
            "MaxAssignments": 9, "AutoApprovalDelayInSeconds": ANY, "LifetimeInSeconds": ANY,
            "AssignmentDurationInSeconds": 3600, "Reward": "5.00", "Title": "Who leads?",
            "Keywords": ANY, "Description": ANY, "Question": ANY,
            "RequesterAnnotation": "leaderid:test-study:1", "QualificationRequirements": ANY,
            "UniqueRequestToken": ANY})
        made = mturk.create_hit(c, sqlite_env.study, spec(url=URL + "?from=mturk&x=1"), sandbox=True)
        stub.assert_no_pending_responses()
    assert made["WorkerLink"] == "https://workersandbox.mturk.com/projects/GROUP00000000000000000001/tasks"
    params = sent[0]
    # The ExternalQuestion XML is well formed, in MTurk's namespace, with the URL (escaped) and height.
    root = ET.fromstring(params["Question"].encode())
    assert root.tag == NS + "ExternalQuestion"
    assert root.find(NS + "ExternalURL").text == URL + "?from=mturk&x=1"
    assert root.find(NS + "FrameHeight").text == "0"
    assert "&amp;" in params["Question"]
    # A token that makes a retry safe, the same for the same command.
    token = params["UniqueRequestToken"]
    assert token.startswith("leaderid-") and len(token) <= 64 and token == made["UniqueRequestToken"]
    assert token == mturk_hit.request_token("test-study", "hit", URL + "?from=mturk&x=1", "sandbox", "1")
    assert token != mturk_hit.request_token("test-study", "hit", URL + "?from=mturk&x=1", "sandbox", "2")
    reqs = {r["QualificationTypeId"]: r for r in params["QualificationRequirements"]}
    assert reqs["000000000000000000L0"]["Comparator"] == "GreaterThanOrEqualTo"
    assert reqs["000000000000000000L0"]["IntegerValues"] == [95]
    assert reqs["00000000000000000071"]["LocaleValues"] == [{"Country": "US"}]
    assert reqs[qid]["Comparator"] == "DoesNotExist"
    assert reqs[qid]["ActionsGuarded"] == "DiscoverPreviewAndAccept"


def test_create_hit_refuses_a_second_of_the_same_batch(sqlite_env: Env) -> None:
    c = client()
    with Stubber(c) as stub:
        stub.add_response("list_hits", {"NumResults": 1, "HITs": [hit()]}, {"MaxResults": 100})
        with pytest.raises(mturk.MTurkError, match="already has HIT .* batch '1'"):
            mturk.create_hit(c, sqlite_env.study, spec(), sandbox=True)
    c = client()
    with Stubber(c) as stub:  # the token was used within 24 hours: MTurk refuses, we explain
        stub.add_response("list_hits", {"NumResults": 0, "HITs": []}, {"MaxResults": 100})
        stub_qualification(stub, exists=True)
        stub.add_client_error("create_hit", "ServiceFault",
                              "AWS.MechanicalTurk.HitAlreadyExists: HIT HIT1 already exists")
        with pytest.raises(mturk.MTurkError, match="same request token"):
            mturk.create_hit(c, sqlite_env.study, spec(), sandbox=True)


@pytest.mark.parametrize("bad, message", [
    ({"url": "http://study.example.org/study/test-study"}, "https"),
    ({"url": "https://study.example.org/study/other"}, "not the participant link"),
    ({"assignments": 0}, "at least 1"),
    ({"country": "USA"}, "two-letter"),
    ({"min_approval": 120}, "percentage"),
])
def test_create_hit_bad_input(sqlite_env: Env, bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        mturk.create_hit(client(), sqlite_env.study, spec(**bad), sandbox=True)


def test_money() -> None:
    assert mturk_hit.parse_money("1.5") == Decimal("1.50")
    for bad in ("0", "-1", "1.005", "abc", "nan"):
        with pytest.raises(ValueError):
            mturk_hit.parse_money(bad)


def complete_on_mturk(env: Env, worker: str, assignment: str) -> str:
    p = Person(env.client.app)
    assert p.enter_mturk(worker=worker, assignment=assignment).status_code == 303
    assert p.consent().status_code == 303
    assert p.pass_check().status_code == 303
    p.page_csrf("/task")
    play(p, random.Random(1))
    assert p.questionnaire().status_code == 303
    with env.db.read() as session:
        return session.scalar(select(Participant.completion_code).join(WorkerIdentity).where(
            WorkerIdentity.assignment_id == assignment))


def answer_xml(code: str) -> str:
    return ('<?xml version="1.0" encoding="UTF-8"?><QuestionFormAnswers xmlns="http://mechanicalturk'
            '.amazonaws.com/AWSMechanicalTurkDataSchemas/2005-10-01/QuestionFormAnswers.xsd"><Answer>'
            f'<QuestionIdentifier>completion_code</QuestionIdentifier><FreeText>{code}</FreeText>'
            '</Answer></QuestionFormAnswers>')


def assignment(aid: str, worker: str, code: str, status: str = "Submitted") -> dict:
    return {"AssignmentId": aid, "WorkerId": worker, "HITId": "HIT0000000000000000000001",
            "AssignmentStatus": status, "Answer": answer_xml(code), "SubmitTime": NOW}


def stub_listing(stub: Stubber, assignments: list[dict]) -> None:
    stub.add_response("list_hits", {"NumResults": 2, "HITs": [hit(), hit("someone else", "HIT9")]},
                      {"MaxResults": 100})
    stub.add_response("list_assignments_for_hit", {"NumResults": len(assignments), "Assignments": assignments},
                      {"HITId": "HIT0000000000000000000001", "MaxResults": 100,
                       "AssignmentStatuses": ["Submitted", "Approved", "Rejected"]})


def test_list_approve_and_bonus(roomy_env: Env) -> None:
    good = complete_on_mturk(roomy_env, "WGOOD", "AGOOD")
    other = complete_on_mturk(roomy_env, "WWRONG", "AWRONG")
    listed = [assignment("AGOOD", "WGOOD", good), assignment("AWRONG", "WWRONG", "NOT-" + other),
              assignment("AUNKNOWN", "WSTRANGER", "X")]
    c = client()
    with Stubber(c) as stub, roomy_env.db.read() as session:
        stub_listing(stub, listed)
        views = mturk.list_assignments(c, session, roomy_env.study)
        stub.add_response("approve_assignment", {}, {"AssignmentId": "AGOOD", "RequesterFeedback": "Thanks"})
        approved, skipped = mturk.approve(c, views, feedback="Thanks")
        stub.assert_no_pending_responses()
    assert [v.verified for v in views] == [True, False, False]
    assert approved == ["AGOOD"] and len(skipped) == 2
    assert "not the session's" in skipped[0] and "no completed session" in skipped[1]
    score = views[0].score
    assert score is not None and score >= 0

    # Bonus per point: the token is fixed per (study, assignment, batch), so a retry never pays twice.
    sent = []
    for _ in range(2):
        c = client()
        calls = captured(c, "SendBonus")
        with Stubber(c) as stub:
            stub.add_response("list_bonus_payments", {"NumResults": 0, "BonusPayments": []},
                              {"AssignmentId": "AGOOD", "MaxResults": 100})
            stub.add_response("send_bonus", {}, {
                "WorkerId": "WGOOD", "BonusAmount": ANY, "AssignmentId": "AGOOD",
                "Reason": "Your score", "UniqueRequestToken": ANY})
            paid, _ = mturk.send_bonuses(c, roomy_env.study, views[:1], reason="Your score",
                                         amount=Decimal("1.25"))
            stub.assert_no_pending_responses()
        assert paid == [("AGOOD", Decimal("1.25"))]
        sent.append(calls[0])
    assert sent[0]["BonusAmount"] == "1.25"
    assert sent[0]["UniqueRequestToken"] == sent[1]["UniqueRequestToken"]
    assert sent[0]["UniqueRequestToken"] == mturk_hit.request_token("test-study", "bonus", "AGOOD", "1")
    # An assignment that already holds a bonus is skipped (no send_bonus call is stubbed).
    c = client()
    with Stubber(c) as stub:
        stub.add_response("list_bonus_payments", {"NumResults": 1, "BonusPayments": [
            {"WorkerId": "WGOOD", "BonusAmount": "1.25", "AssignmentId": "AGOOD", "Reason": "x",
             "GrantTime": NOW}]}, {"AssignmentId": "AGOOD", "MaxResults": 100})
        paid, skipped = mturk.send_bonuses(c, roomy_env.study, views[:1], reason="r",
                                           amount=Decimal("0.50"))
        stub.assert_no_pending_responses()
    assert paid == [] and "already has a bonus" in skipped[0]
    # Per point: the database's score of the session times the rate, in whole cents.
    assert mturk.bonus_amount(views[0], None, Decimal("0.013")) == \
        (Decimal(score) * Decimal("0.013")).quantize(Decimal("0.01"))
    with pytest.raises(ValueError, match="exactly one"):
        mturk.send_bonuses(client(), roomy_env.study, views, reason="r")


def test_block_repeat_and_cli(roomy_env: Env, monkeypatch: pytest.MonkeyPatch, capsys) -> None:  # noqa: ANN001
    complete_on_mturk(roomy_env, "WONE", "AONE")
    started = Person(roomy_env.client.app)
    assert started.enter_mturk(worker="WTWO", assignment="ATWO").status_code == 303
    c = client()
    calls = captured(c, "AssociateQualificationWithWorker")
    monkeypatch.setattr(mturk, "make_client", lambda sandbox, profile=None: c)
    settings = roomy_env.settings
    monkeypatch.setenv("LEADERID_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("DATABASE_URL", roomy_env.db.url)
    monkeypatch.setenv("LEADERID_SECRET_KEY", "test-secret-key")
    get_settings.cache_clear()
    try:
        with Stubber(c) as stub:
            qid = stub_qualification(stub, exists=True)
            for worker in ("WONE", "WTWO"):
                stub.add_response("associate_qualification_with_worker", {}, {
                    "QualificationTypeId": qid, "WorkerId": worker, "IntegerValue": 1,
                    "SendNotification": False})
            assert main(["mturk", "block-repeat", "--study", "test-study", "--sandbox"]) == 0
            stub.assert_no_pending_responses()
        assert [x["WorkerId"] for x in calls] == ["WONE", "WTWO"]
        assert "granted to 2 worker(s)" in capsys.readouterr().out
        # Live MTurk has none of these sandbox workers: nothing is sent.
        with Stubber(c) as stub:
            stub_qualification(stub, exists=True)
            assert main(["mturk", "block-repeat", "--study", "test-study"]) == 0
        assert "granted to 0 worker(s)" in capsys.readouterr().out
        # create-hit from the command line prints the worker link.
        with Stubber(c) as stub:
            stub.add_response("list_hits", {"NumResults": 0, "HITs": []}, {"MaxResults": 100})
            stub_qualification(stub, exists=True)
            stub.add_response("create_hit", {"HIT": hit()}, None)
            assert main(["mturk", "create-hit", "--study", "test-study", "--url", URL, "--sandbox",
                         "--reward", "2.50", "--assignments", "12"]) == 0
        out = capsys.readouterr().out
        assert "workersandbox.mturk.com/projects/GROUP00000000000000000001/tasks" in out
        assert "$42.00" in out  # 12 x 2.50 plus the 40 % fee of HITs with 10+ assignments
        assert main(["mturk", "create-hit", "--study", "nope", "--url", URL, "--reward", "1",
                     "--assignments", "1"]) == 2
        assert "no study 'nope'" in capsys.readouterr().err
    finally:
        get_settings.cache_clear()


def test_review_and_bonuses_recorded_in_the_ledger(roomy_env: Env) -> None:
    from app.researcher import mturk_review
    from app.storage.models import BonusBatch, BonusPayment

    good = complete_on_mturk(roomy_env, "WGOOD", "AGOOD")
    listed = [assignment("AGOOD", "WGOOD", good), assignment("AUNKNOWN", "WSTRANGER", "X")]
    c = client()
    with Stubber(c) as stub, roomy_env.db.read() as session:
        stub_listing(stub, listed)
        views = mturk.list_assignments(c, session, roomy_env.study)
        rows = mturk_review.reconcile_assignments(session, roomy_env.study, "secret", views)
    assert [r.verdict for r in rows] == ["approve", "no_data"]
    assert rows[0].paid_score == views[0].score
    workers = {v.assignment_id: v.worker_id for v in views}
    kwargs = dict(reason="Your score", amount=Decimal("0.75"), per_point=None, label="2")
    # Without --pay nothing is sent and nothing recorded.
    run = mturk_review.pay_recorded(client(), roomy_env.db, roomy_env.study, rows, workers,
                                    pay=False, **kwargs)
    assert [o.recipient for o in run.new] == ["AGOOD"] and run.sent == []
    with roomy_env.db.read() as session:
        assert session.scalar(select(BonusBatch.id)) is None
    c = client()
    sent = captured(c, "SendBonus")
    with Stubber(c) as stub:
        stub.add_response("send_bonus", {}, None)
        run = mturk_review.pay_recorded(c, roomy_env.db, roomy_env.study, rows, workers, pay=True, **kwargs)
        stub.assert_no_pending_responses()
    assert run.sent == [("AGOOD", Decimal("0.75"))]
    assert sent[0]["UniqueRequestToken"] == mturk_hit.request_token("test-study", "bonus", "AGOOD", "2")
    with roomy_env.db.read() as session:
        batch = session.scalars(select(BonusBatch)).one()
        payment = session.scalars(select(BonusPayment)).one()
        assert (batch.platform, batch.state, batch.total_cents) == ("mturk", "paid", 75)
        assert (payment.recipient, payment.amount_cents, payment.paid_at is not None) == ("AGOOD", 75, True)
    # Again: the ledger holds the round's payment, so MTurk is not called at all.
    c = client()
    with Stubber(c) as stub:
        run = mturk_review.pay_recorded(c, roomy_env.db, roomy_env.study, rows, workers, pay=True, **kwargs)
        stub.assert_no_pending_responses()
    assert run.new == [] and run.sent == []


def test_review_and_bonus_commands(roomy_env: Env, monkeypatch: pytest.MonkeyPatch, capsys,  # noqa: ANN001
                                   tmp_path: Path) -> None:
    from app.storage.models import BonusPayment

    good = complete_on_mturk(roomy_env, "WGOOD", "AGOOD")
    listed = [assignment("AGOOD", "WGOOD", good), assignment("AWRONG", "WGOOD2", "NOPE")]
    c = client()
    monkeypatch.setattr(mturk, "make_client", lambda sandbox, profile=None: c)
    monkeypatch.setenv("LEADERID_DATA_DIR", str(roomy_env.settings.data_dir))
    monkeypatch.setenv("DATABASE_URL", roomy_env.db.url)
    monkeypatch.setenv("LEADERID_SECRET_KEY", "test-secret-key")
    monkeypatch.chdir(tmp_path)
    get_settings.cache_clear()
    try:
        with Stubber(c) as stub:
            stub_listing(stub, listed)
            assert main(["mturk", "review", "--study", "test-study", "--sandbox"]) == 0
        out = capsys.readouterr().out
        assert "1 ready to approve" in out and "1 no completed session on the site" in out
        assert (tmp_path / "test-study-mturk-review.csv").is_file()
        bonus = ["mturk", "bonus", "--study", "test-study", "--sandbox", "--amount", "0.40",
                 "--reason", "Your score"]
        with Stubber(c) as stub:  # without --pay: no send_bonus is stubbed, so none may happen
            stub_listing(stub, listed)
            assert main(bonus) == 0
        out = capsys.readouterr().out
        assert "would pay 1 bonus(es), $0.40" in out and "dry run" in out
        for again in range(2):
            with Stubber(c) as stub:
                stub_listing(stub, listed)
                if not again:
                    stub.add_response("list_bonus_payments", {"NumResults": 0, "BonusPayments": []},
                                      {"AssignmentId": "AGOOD", "MaxResults": 100})
                    stub.add_response("send_bonus", {}, None)
                assert main([*bonus, "--pay"]) == 0
                stub.assert_no_pending_responses()
            assert f"paid {0 if again else 1} bonus(es)" in capsys.readouterr().out
        with roomy_env.db.read() as session:
            assert session.scalars(select(BonusPayment.recipient)).all() == ["AGOOD"]
            status = session.scalar(select(WorkerIdentity.platform_status).where(
                WorkerIdentity.assignment_id == "AGOOD"))
        assert status == "Submitted"
    finally:
        get_settings.cache_clear()
