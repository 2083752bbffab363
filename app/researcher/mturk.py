"""Amazon Mechanical Turk requester side of a study, with boto3: HITs, approvals, bonuses, blocks.

- ``create_hit``: an ExternalQuestion HIT that opens the study's participant link in MTurk's frame,
  with qualification requirements (approval rate, locale, and ``DoesNotExist`` on the study's
  "took part" qualification so repeat workers never see it) and a ``UniqueRequestToken`` derived
  from the study, URL and ``batch`` label, so running the same command twice creates one HIT.
- ``list_assignments``: the study's HITs (found by their ``RequesterAnnotation``) and their
  assignments, each checked against the database: did that worker complete, with that code?
- ``approve``: approves submitted assignments whose completion the database confirms.
- ``send_bonuses``: ``send_bonus`` with a ``UniqueRequestToken`` per (study, assignment, batch), so
  a retry never pays twice; an assignment that already holds a bonus is skipped unless a new batch
  label is given.
- ``block_repeat``: grants the study's qualification to every MTurk worker in the database for it.

Credentials come from the standard AWS configuration (environment variables, ``~/.aws``,
``AWS_PROFILE`` or ``profile``). MTurk lives in us-east-1; ``sandbox`` uses the requester sandbox.
Worker ids are read from ``worker_identities`` only here, never from the research tables.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.participant.scoring import paid_scores
from app.researcher.mturk_hit import (
    CODE_FIELD,
    HitSpec,
    annotation,
    check_hit,
    repeat_qualification_name,
    request_token,
    submitted_fields,
    worker_link,
)
from app.storage.models import Participant, ParticipantStatus, WorkerIdentity
from app.study.store import StudyContext

__all__ = ["SANDBOX_ENDPOINT", "AssignmentView", "MTurkError", "approve", "block_repeat",
           "bonus_amount", "create_hit", "list_assignments", "make_client", "send_bonuses",
           "study_hits"]

SANDBOX_ENDPOINT = "https://mturk-requester-sandbox.us-east-1.amazonaws.com"
LIVE_ENDPOINT = "https://mturk-requester.us-east-1.amazonaws.com"
REGION = "us-east-1"


class MTurkError(ValueError):
    """A request MTurk refused, or an MTurk setup problem; the message says what to do."""


def make_client(sandbox: bool, profile: str | None = None) -> Any:
    """A boto3 MTurk client (us-east-1; the requester sandbox when ``sandbox``)."""
    import boto3
    from botocore.exceptions import ProfileNotFound

    try:
        session = boto3.Session(profile_name=profile) if profile else boto3.Session()
    except ProfileNotFound as exc:
        raise MTurkError(f"{exc}; list your profiles with `aws configure list-profiles`") from None
    return session.client("mturk", region_name=REGION,
                          endpoint_url=SANDBOX_ENDPOINT if sandbox else LIVE_ENDPOINT)


def _call(client: Any, operation: str, **params: Any) -> dict[str, Any]:
    """One API call; credential and service errors become ``MTurkError`` with a clear message."""
    from botocore.exceptions import ClientError, NoCredentialsError, PartialCredentialsError

    try:
        return getattr(client, operation)(**params)
    except (NoCredentialsError, PartialCredentialsError) as exc:
        raise MTurkError(f"{exc}: set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, run `aws configure`, "
                         f"or choose a profile (AWS_PROFILE / --profile)") from None
    except ClientError as exc:
        error = exc.response.get("Error", {})
        raise MTurkError(f"MTurk refused {operation}: {error.get('Code', '?')}: "
                         f"{error.get('Message', exc)}") from exc


def _pages(client: Any, operation: str, key: str, **params: Any) -> Iterator[dict[str, Any]]:
    token = None
    while True:
        page = _call(client, operation, **params, **({"NextToken": token} if token else {}))
        yield from page.get(key, [])
        token = page.get("NextToken")
        if not token or not page.get(key):
            return


def repeat_qualification(client: Any, slug: str) -> str:
    """Id of the study's "took part" qualification type (created on first use)."""
    name = repeat_qualification_name(slug)
    for qual in _pages(client, "list_qualification_types", "QualificationTypes", Query=name,
                       MustBeRequestable=False, MustBeOwnedByCaller=True, MaxResults=100):
        if qual.get("Name") == name:
            return qual["QualificationTypeId"]
    created = _call(client, "create_qualification_type", Name=name, Keywords="leaderid",
                    Description=f"Took part in the leaderid study {slug}; such workers may not "
                                f"take it again.", QualificationTypeStatus="Active")
    return created["QualificationType"]["QualificationTypeId"]


def create_hit(client: Any, study: StudyContext, spec: HitSpec, sandbox: bool,
               exclude_studies: Iterable[str] = ()) -> dict[str, Any]:
    """Create the HIT; returns MTurk's ``HIT`` plus ``WorkerLink`` and ``UniqueRequestToken``."""
    question, requirements = check_hit(study, spec)
    token = request_token(study.slug, "hit", spec.url, "sandbox" if sandbox else "live", spec.batch)
    label = annotation(study.slug, spec.batch)
    # The request token protects a retry for 24 hours; the annotation protects one after that.
    earlier = [h for h in study_hits(client, study.slug) if h.get("RequesterAnnotation") == label]
    if earlier:
        raise MTurkError(f"study {study.slug!r} already has HIT {earlier[0]['HITId']} of batch "
                         f"{spec.batch!r}; see it with `leaderid mturk list`, or give a new --batch "
                         f"label to post another HIT")
    for slug in dict.fromkeys([study.slug, *exclude_studies]):
        qid = repeat_qualification(client, slug)
        requirements.append({"QualificationTypeId": qid, "Comparator": "DoesNotExist",
                             "ActionsGuarded": "DiscoverPreviewAndAccept"})
    try:
        response = _call(
            client, "create_hit",
            MaxAssignments=spec.assignments, AutoApprovalDelayInSeconds=spec.auto_approve_s,
            LifetimeInSeconds=spec.lifetime_s, AssignmentDurationInSeconds=spec.duration_s,
            Reward=str(spec.reward), Title=spec.title, Keywords=spec.keywords,
            Description=spec.description, Question=question, RequesterAnnotation=label,
            QualificationRequirements=requirements, UniqueRequestToken=token)
    except MTurkError as exc:
        if "HitAlreadyExists" in str(exc) or "already exists" in str(exc):
            raise MTurkError(f"MTurk already has the HIT of this command (same request token: "
                             f"study, URL and batch {spec.batch!r}): {exc}. See it with `leaderid "
                             f"mturk list`; to post another HIT give a new --batch label") from None
        raise
    hit = dict(response["HIT"])
    hit["WorkerLink"] = worker_link(hit["HITGroupId"], sandbox)
    hit["UniqueRequestToken"] = token
    return hit


# ------------------------------------------------------------------------------ assignments

@dataclass(frozen=True)
class AssignmentView:
    hit_id: str
    assignment_id: str
    worker_id: str
    status: str                 # Submitted | Approved | Rejected
    submitted_code: str | None  # what the worker's form sent
    db_status: str | None       # the participant's status in the database (None: not found)
    db_code: str | None
    score: int | None

    @property
    def verified(self) -> bool:
        """The database holds a completed session for this assignment with the submitted code."""
        return (self.db_status == ParticipantStatus.COMPLETED and self.db_code is not None
                and self.submitted_code == self.db_code)


def study_hits(client: Any, slug: str) -> list[dict[str, Any]]:
    """The requester's HITs that belong to the study (by their annotation)."""
    prefix = annotation(slug, "")
    return [h for h in _pages(client, "list_hits", "HITs", MaxResults=100)
            if str(h.get("RequesterAnnotation", "")).startswith(prefix)]


def _participants_by_assignment(session: Session, study: StudyContext) -> dict[str, tuple]:
    rows = session.execute(
        select(WorkerIdentity.assignment_id, WorkerIdentity.worker_id, Participant)
        .join(Participant, Participant.id == WorkerIdentity.participant_id)
        .where(WorkerIdentity.study_id == study.id, WorkerIdentity.platform == "mturk")).all()
    return {a: (w, p) for a, w, p in rows if a}


def _score(session: Session, participant: Participant) -> int:
    """The paid score (app.participant.scoring.PAID_SCORE)."""
    return paid_scores(session, [participant.id])[participant.id]


def list_assignments(client: Any, session: Session, study: StudyContext,
                     hits: list[dict[str, Any]] | None = None) -> list[AssignmentView]:
    """Every submitted, approved or rejected assignment of the study's HITs, checked in the DB."""
    known = _participants_by_assignment(session, study)
    views = []
    for hit in hits if hits is not None else study_hits(client, study.slug):
        for a in _pages(client, "list_assignments_for_hit", "Assignments", HITId=hit["HITId"],
                        AssignmentStatuses=["Submitted", "Approved", "Rejected"], MaxResults=100):
            found = known.get(a["AssignmentId"])
            participant = found[1] if found and found[0] == a["WorkerId"] else None
            views.append(AssignmentView(
                hit_id=hit["HITId"], assignment_id=a["AssignmentId"], worker_id=a["WorkerId"],
                status=a["AssignmentStatus"],
                submitted_code=submitted_fields(a.get("Answer")).get(CODE_FIELD),
                db_status=participant.status if participant else None,
                db_code=participant.completion_code if participant else None,
                score=_score(session, participant) if participant else None))
    return views


def approve(client: Any, views: Iterable[AssignmentView], only: Iterable[str] = (),
            feedback: str | None = None, dry_run: bool = False) -> tuple[list[str], list[str]]:
    """Approve submitted assignments: the verified ones, or exactly ``only`` when given.

    Returns (approved, skipped-with-reason).
    """
    chosen = set(only)
    approved, skipped = [], []
    for v in views:
        if chosen and v.assignment_id not in chosen:
            continue
        if v.status != "Submitted":
            skipped.append(f"{v.assignment_id}: already {v.status.lower()}")
            continue
        if not chosen and not v.verified:
            why = ("no completed session in the database" if v.db_status != ParticipantStatus.COMPLETED
                   else f"submitted code {v.submitted_code!r} is not the session's")
            skipped.append(f"{v.assignment_id}: {why} (approve it by name with --assignment if right)")
            continue
        if not dry_run:
            params: dict[str, Any] = {"AssignmentId": v.assignment_id}
            if feedback:
                params["RequesterFeedback"] = feedback
            _call(client, "approve_assignment", **params)
        approved.append(v.assignment_id)
    missing = chosen - {v.assignment_id for v in views}
    skipped += [f"{a}: not an assignment of this study's HITs" for a in sorted(missing)]
    return approved, skipped


def bonus_amount(view: AssignmentView, amount: Decimal | None, per_point: Decimal | None) -> Decimal:
    if amount is not None:
        return amount
    assert per_point is not None
    return (per_point * (view.score or 0)).quantize(Decimal("0.01"), ROUND_HALF_UP)


def send_bonuses(client: Any, study: StudyContext, views: Iterable[AssignmentView], *, reason: str,
                 amount: Decimal | None = None, per_point: Decimal | None = None,
                 only: Iterable[str] = (), batch: str = "1",
                 dry_run: bool = False) -> tuple[list[tuple[str, Decimal]], list[str]]:
    """Pay bonuses to completed (verified or named) assignments; returns (paid, skipped)."""
    if (amount is None) == (per_point is None):
        raise ValueError("give exactly one of --amount (dollars each) or --per-point (dollars per point)")
    if not reason.strip():
        raise ValueError("--reason is required: MTurk shows it to the worker with the bonus")
    chosen = set(only)
    paid, skipped = [], []
    for v in views:
        if chosen and v.assignment_id not in chosen:
            continue
        if not chosen and not v.verified:
            skipped.append(f"{v.assignment_id}: not a verified completion")
            continue
        if v.status == "Rejected":
            skipped.append(f"{v.assignment_id}: rejected")
            continue
        value = bonus_amount(v, amount, per_point)
        if value <= 0:
            skipped.append(f"{v.assignment_id}: bonus would be {value}")
            continue
        if batch == "1":
            earlier = list(_pages(client, "list_bonus_payments", "BonusPayments",
                                  AssignmentId=v.assignment_id, MaxResults=100))
            if earlier:
                skipped.append(f"{v.assignment_id}: already has a bonus of "
                               f"${earlier[0].get('BonusAmount')} (give --batch NAME to pay another)")
                continue
        if not dry_run:
            _call(client, "send_bonus", WorkerId=v.worker_id, BonusAmount=str(value),
                  AssignmentId=v.assignment_id, Reason=reason,
                  UniqueRequestToken=request_token(study.slug, "bonus", v.assignment_id, batch))
        paid.append((v.assignment_id, value))
    return paid, skipped


def study_workers(session: Session, study: StudyContext, sandbox: bool) -> list[str]:
    """Distinct MTurk worker ids of the study in the database (sandbox or live sessions)."""
    mode = "sandbox" if sandbox else "live"
    rows = session.scalars(
        select(WorkerIdentity.worker_id).join(Participant, Participant.id == WorkerIdentity.participant_id)
        .where(WorkerIdentity.study_id == study.id, WorkerIdentity.platform == "mturk",
               Participant.mode == mode)
        .distinct().order_by(WorkerIdentity.worker_id)).all()
    return list(rows)


def block_repeat(client: Any, session: Session, study: StudyContext, sandbox: bool) -> tuple[str, list[str]]:
    """Grant the study's "took part" qualification to each of its workers; returns (type id, workers)."""
    qid = repeat_qualification(client, study.slug)
    workers = study_workers(session, study, sandbox)
    for worker in workers:
        _call(client, "associate_qualification_with_worker", QualificationTypeId=qid, WorkerId=worker,
              IntegerValue=1, SendNotification=False)
    return qid, workers
