"""Privacy: platform identities live in their own table and never reach an export or a researcher
page; participants appear under a keyed pseudonym; withdrawal deletes the answers and says so."""

from __future__ import annotations

import csv
import io
import zipfile

from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.researcher.study_pages import FILES
from app.security import pseudonym
from app.storage.models import Answer, Base, Participant, ParticipantStatus, Trial, WorkerIdentity
from tests.app.flow import Person
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env

IDENTITY_WORDS = ("worker", "assignment", "hit_id", "prolific", "turk")
STUDY_LEVEL = {("studies", "prolific_study_id")}
"""Platform ids of a study, not of a person: the Prolific study a study is linked to (issue 43)."""


def test_platform_identities_only_in_their_own_table() -> None:
    for table in Base.metadata.sorted_tables:
        named = [c.name for c in table.columns if any(w in c.name for w in IDENTITY_WORDS)
                 and (table.name, c.name) not in STUDY_LEVEL]
        if table.name == "worker_identities":
            assert {"worker_id", "assignment_id", "hit_id", "turk_submit_to"} <= set(named)
        else:
            assert named == [], (table.name, named)


def _researcher(env: Env) -> TestClient:
    client = TestClient(env.client.app, raise_server_exceptions=False)
    assert sign_in(client, "test-researcher-token").status_code == 303
    return client


def test_exports_carry_pseudonyms_and_no_platform_ids(sqlite_env: Env) -> None:
    env = sqlite_env
    ids = {"workers": ["WPRIVACY0SECRET", "WPRIVACY1SECRET"], "assignments": [], "hits": []}
    for i, worker in enumerate(ids["workers"]):
        person = Person(env.client.app)
        assignment, hit = f"APRIVACY{i}ASSIGN", f"HPRIVACY{i}HIT"
        ids["assignments"].append(assignment)
        ids["hits"].append(hit)
        assert person.get("", assignmentId=assignment, hitId=hit, workerId=worker,
                          turkSubmitTo="https://workersandbox.mturk.com").status_code == 303
        person.consent()
        person.pass_check()
        person.page_csrf("/task")
        person.play_all()
        person.questionnaire()
    prolific = Person(env.client.app)
    assert prolific.get("", PROLIFIC_PID="PPROLIFICSECRET", STUDY_ID="SPROLIFIC",
                        SESSION_ID="XPROLIFICSESSION").status_code == 303
    with env.db.read() as s:
        people = s.scalars(select(Participant)).all()
        public_ids = [p.public_id for p in people]
        token_hashes = [p.session_token_hash for p in people]
        codes = [p.completion_code for p in people if p.completion_code]
    secrets_ = [*ids["workers"], *ids["assignments"], *ids["hits"], "PPROLIFICSECRET",
                "XPROLIFICSESSION", *public_ids, *token_hashes]
    researcher = _researcher(env)
    slug = env.study.slug
    bodies = {}
    for name in FILES:
        if name.startswith("human-vs-ai"):
            continue  # rolls the bundled observer out; its rows use the same pseudonyms
        response = researcher.get(f"/researcher/studies/{slug}/export/{name}")
        assert response.status_code == 200, name
        bodies[name] = response.content
    with zipfile.ZipFile(io.BytesIO(bodies["export.zip"])) as archive:
        for member in archive.namelist():
            bodies[member] = archive.read(member)
    bodies["monitor"] = researcher.get(f"/researcher/studies/{slug}").content
    bodies["home"] = researcher.get("/researcher").content
    for name, body in bodies.items():
        for value in secrets_:
            assert value.encode() not in body, f"{value} in {name}"
    rows = list(csv.DictReader(io.StringIO(bodies["participants.csv"].decode())))
    expected = {pseudonym(env.settings.secret(), p) for p in public_ids}
    assert {r["participant_id"] for r in rows} == expected
    # Keyed: without the site's secret the pseudonyms cannot be recomputed from the public ids.
    assert not expected & {pseudonym("another-secret", p) for p in public_ids}
    trial_ids = {r["participant_id"] for r in csv.DictReader(io.StringIO(bodies["trials.csv"].decode()))}
    assert trial_ids <= expected and len(trial_ids) == 2
    assert all(c.encode() not in bodies["trials.csv"] for c in codes)


def test_withdrawal_deletes_the_answers_and_says_so(sqlite_env: Env) -> None:
    env = sqlite_env
    stays = Person(env.client.app)
    stays.begin()
    stays.play_all()
    leaves = Person(env.client.app)
    assert leaves.enter_mturk(worker="WLEAVES").status_code == 303
    leaves.consent()
    leaves.pass_check()
    leaves.page_csrf("/task")
    first = leaves.trial().json()["trial"]["token"]
    assert leaves.answer(first, 1).status_code == 200
    with env.db.read() as s:
        leaver = s.scalar(select(Participant).where(Participant.platform == "mturk"))
        assert s.scalar(select(func.count()).where(Answer.participant_id == leaver.id)) == 1
    confirm = leaves.follow("/withdraw")
    assert "all your answers are deleted" in confirm.text
    csrf = leaves.page_csrf("/withdraw")
    done = leaves.post_form("/withdraw", {"csrf_token": csrf})
    assert done.status_code == 303 and done.headers["location"].endswith("/withdrawn")
    page = leaves.follow("/withdrawn")
    assert "Your answers have been deleted" in page.text and "return the HIT" in page.text
    with env.db.read() as s:
        row = s.get(Participant, leaver.id)
        assert row.status == ParticipantStatus.WITHDRAWN and row.withdrawn_at is not None
        assert row.questionnaire is None and row.completion_code is None
        assert s.scalar(select(func.count()).where(Answer.participant_id == leaver.id)) == 0
        assert s.scalar(select(func.count()).where(Trial.participant_id == leaver.id)) == 0
        assert s.scalar(select(func.count()).select_from(Answer)) == env.study.total_trials  # the other's
        # The worker id stays, apart, only so that the same worker cannot take part again.
        assert s.scalar(select(WorkerIdentity.worker_id).where(
            WorkerIdentity.participant_id == leaver.id)) == "WLEAVES"
    api = leaves.trial()
    assert api.status_code == 410 and "answers were deleted" in api.json()["detail"]
    again = Person(env.client.app).enter_mturk(worker="WLEAVES")
    assert again.status_code == 403 and "already taken part" in again.text
    researcher = _researcher(env)
    trials = researcher.get(f"/researcher/studies/{env.study.slug}/export/trials.csv").text
    gone = pseudonym(env.settings.secret(), leaver.public_id)
    assert gone not in trials and len(list(csv.DictReader(io.StringIO(trials)))) == env.study.total_trials
