"""``leaderid prolific …``: the study on Prolific from the command line (arguments and handlers).

Every command reads the study database of the settings (``LEADERID_DATA_DIR``, ``DATABASE_URL``),
the token from ``PROLIFIC_TOKEN`` and the API's address from ``LEADERID_PROLIFIC_API_URL``.
Commands that move money (``approve`` pays the reward, ``bonus`` the bonuses) only say what they
would do unless ``--pay`` is given.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

from app.researcher.study_lookup import open_study

BATCH = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
MIN_REJECTION_MESSAGE = 100  # Prolific's minimum for a rejection's message


def _api(settings: Any) -> Any:
    from app.researcher.prolific.api import ProlificAPI

    token = settings.prolific_token.get_secret_value() if settings.prolific_token else ""
    return ProlificAPI(token, settings.prolific_api_url)


def _linked(study: Any, prolific_id: str | None) -> str:
    if not prolific_id:
        raise ValueError(f"study {study.slug!r} has no Prolific study yet: make its draft with "
                         f"`leaderid prolific create --study {study.slug} --reward CENTS --minutes M`")
    return prolific_id


def create(args: argparse.Namespace) -> int:
    from sqlalchemy import update

    from app.researcher.prolific.study import draft_payload
    from app.storage.models import Study

    with open_study(args.study) as (settings, db, study, prolific_id):
        payload = draft_payload(study, settings.public_url, reward_cents=args.reward,
                                minutes=args.minutes, places=args.places, max_minutes=args.max_minutes)
        if args.dry_run:
            print(json.dumps(payload, indent=2))
            return 0
        if prolific_id:
            raise ValueError(f"study {study.slug!r} already has the Prolific study {prolific_id}; "
                             f"change it in Prolific, or publish it with `leaderid prolific publish "
                             f"--study {study.slug}`")
        made = _api(settings).create_study(payload)
        with db.write() as session:
            session.execute(update(Study).where(Study.id == study.id)
                            .values(prolific_study_id=str(made["id"])))
    print(f"created the draft Prolific study {made['id']} ({made.get('status', 'UNPUBLISHED')}) "
          f"for {study.slug!r}: {payload['total_available_places']} places at {args.reward} cents, "
          f"{args.minutes} min; publish it with `leaderid prolific publish --study {study.slug}`")
    return 0


def transition(args: argparse.Namespace) -> int:
    from app.researcher.prolific.study import TRANSITIONS

    action = TRANSITIONS[args.prolific_command]
    with open_study(args.study) as (settings, _, study, prolific_id):
        answer = _api(settings).transition_study(_linked(study, prolific_id), action)
    print(f"Prolific study {prolific_id}: {action} sent; it is now {answer.get('status', '?')}")
    return 0


def status(args: argparse.Namespace) -> int:
    from app.researcher.recruitment import places_to_add, record_snapshot, site_counts
    from app.storage.models import utcnow

    with open_study(args.study) as (settings, db, study, prolific_id):
        api = _api(settings)
        pid = _linked(study, prolific_id)
        remote, counts = api.study(pid), api.submission_counts(pid)
        with db.write() as session:
            site = site_counts(session, study, "prolific", utcnow())
            record_snapshot(session, study, "prolific", {
                "study_id": pid, "status": remote.get("status"),
                "places": remote.get("total_available_places"), "counts": counts})
    places = remote.get("total_available_places")
    print(f"Prolific study {pid} [{remote.get('status', '?')}]: {places} places")
    for name, n in sorted(counts.items()):
        print(f"  Prolific {name:<18} {n}")
    for name in ("completed", "in_progress", "withdrawn", "excluded"):
        print(f"  site     {name:<18} {site[name]}")
    add = places_to_add(study, places, counts, site)
    if study.definition.assignment.replace_excluded:
        print(f"  replace_excluded = true: {site['excluded']} excluded participant(s) leave their "
              f"place; add {add} place(s) on Prolific to reach the study's target"
              if add else "  replace_excluded = true: no places to add")
    return 0


def _reconciled(settings: Any, db: Any, study: Any, pid: str) -> tuple[Any, list, list]:
    from app.researcher.prolific.reconcile import reconcile
    from app.researcher.reconcile import record_statuses
    from app.researcher.recruitment import record_snapshot, status_counts
    from app.storage.models import utcnow

    api = _api(settings)
    submissions = api.submissions(pid)
    with db.write() as session:
        rows = reconcile(session, study, settings.secret(), submissions)
        record_statuses(session, study, rows, utcnow())
        record_snapshot(session, study, "prolific", {"study_id": pid,
                                                     "counts": status_counts(submissions)})
    return api, submissions, rows


def review(args: argparse.Namespace) -> int:
    from app.researcher.reconcile import print_table, write_csv

    message = (args.message or "").strip()
    if args.reject_failed_checks and len(message) < MIN_REJECTION_MESSAGE:
        raise ValueError(f"--reject-failed-checks needs --message with at least "
                         f"{MIN_REJECTION_MESSAGE} characters (Prolific's rule; it is shown to "
                         f"the participant); got {len(message)}")
    with open_study(args.study) as (settings, db, study, prolific_id):
        api, _, rows = _reconciled(settings, db, study, _linked(study, prolific_id))
        print_table(rows)
        path = write_csv(rows, Path(args.csv or f"{study.slug}-prolific-review.csv"))
        print(f"wrote {path}")
        failed = [r for r in rows if r.verdict == "failed_check"]
        if failed and not args.reject_failed_checks:
            print(f"{len(failed)} submission(s) may be rejected (FAILED_CHECK); nothing is rejected "
                  f"unless you pass --reject-failed-checks --message TEXT")
        if args.reject_failed_checks:
            from app.researcher.reconcile import record_statuses
            from app.storage.models import utcnow

            for r in failed:
                api.reject(r.recipient, message, "FAILED_CHECK")
                with db.write() as session:  # what Prolific now says of it, for the monitor
                    record_statuses(session, study, [_as(r, "REJECTED")], utcnow())
                print(f"  rejected {r.recipient} (FAILED_CHECK)")
    return 0


def approve(args: argparse.Namespace) -> int:
    from app.researcher.reconcile import record_statuses
    from app.storage.models import utcnow

    with open_study(args.study) as (settings, db, study, prolific_id):
        api, _, rows = _reconciled(settings, db, study, _linked(study, prolific_id))
        ready = [r for r in rows if r.verdict == "approve"]
        ids = [r.recipient for r in ready]
        print(f"{len(ids)} submission(s) ready to approve (the site holds each one's completed "
              f"session with the right code, and the catch-trial rule keeps it)")
        for r in ready:
            print(f"  {r.recipient} (participant {r.participant}, paid score {r.paid_score})")
        if not args.pay:
            print("dry run: nothing approved, nothing paid; --pay approves them (Prolific then "
                  "pays each one's reward)")
            return 0
        if ids:
            with db.write() as session:  # before: the request is about to go out
                record_statuses(session, study, [_as(r, "APPROVING") for r in ready], utcnow())
            api.bulk_approve(ids)
            with db.write() as session:
                record_statuses(session, study, [_as(r, "APPROVED") for r in ready], utcnow())
    print(f"approved {len(ids)} submission(s) on Prolific")
    return 0


def _as(row: Any, state: str) -> Any:
    from dataclasses import replace

    return replace(row, platform_status=state)


def bonus(args: argparse.Namespace) -> int:
    from app.researcher.ledger import Owed, owed_amount, parse_rate
    from app.researcher.prolific.bonus import csv_bonuses, run_bonuses

    amount = parse_rate(args.amount, "--amount") if args.amount else None
    per_point = parse_rate(args.per_point, "--per-point") if args.per_point else None
    with open_study(args.study) as (settings, db, study, prolific_id):
        pid = _linked(study, prolific_id)
        api, _, rows = _reconciled(settings, db, study, pid)
        owed, skipped = [], []
        for r in rows:
            if r.verdict not in ("approve", "approved"):
                if r.verdict in ("failed_check", "wrong_code", "no_data"):
                    skipped.append(f"{r.recipient}: {r.verdict} ({r.note})")
                continue
            value = owed_amount(r.paid_score, amount, per_point)
            if value <= 0:
                skipped.append(f"{r.recipient}: the bonus would be {value}")
                continue
            owed.append(Owed(r.recipient, r.participant_pk, r.paid_score, value))
        run = run_bonuses(api, db, study, pid, owed, args.batch, args.pay,
                          submissions=lambda: api.submissions(pid))
    for batch_id, text in run.finished:
        print(f"batch {batch_id}: {text}")
    for batch_id, text in run.waiting:
        print(f"batch {batch_id}: {text}")
    verb = "paid" if args.pay else "would pay"
    print(f"{verb} {len(run.new)} new bonus(es), {run.total} in all in the study's currency "
          f"(round {args.batch!r}{', batch ' + str(run.paid_batch) if run.paid_batch else ''})")
    if run.new:
        print("submission_id,amount")
        print(csv_bonuses([(o.recipient, o.amount) for o in run.new]), end="")
    for line in skipped:
        print(f"  skipped {line}")
    if not args.pay:
        print("dry run: no money moved; --pay pays these bonuses")
    return 0


# ------------------------------------------------------------------------------ arguments

def _batch(value: str) -> str:
    if not BATCH.match(value):
        raise argparse.ArgumentTypeError("a round label is 1-64 letters, digits, '.', '_' or '-'")
    return value


def group_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Prolific's researcher API v1: token from PROLIFIC_TOKEN, address from "
                     "LEADERID_PROLIFIC_API_URL (default https://api.prolific.com).")


def study_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--study", required=True, metavar="NAME", help="the study's name (URL slug)")


def create_arguments(p: argparse.ArgumentParser) -> None:
    study_arguments(p)
    p.add_argument("--reward", required=True, type=int, metavar="CENTS",
                   help="payment per participant in cents of the workspace's currency (450 = 4.50)")
    p.add_argument("--minutes", required=True, type=int, metavar="M", help="estimated completion time")
    p.add_argument("--places", type=int, metavar="N",
                   help="default: participants_per_condition × conditions of the study file")
    p.add_argument("--max-minutes", type=int, metavar="M", help="maximum allowed time (optional)")
    p.add_argument("--dry-run", action="store_true", help="print the JSON that would be sent")


def review_arguments(p: argparse.ArgumentParser) -> None:
    study_arguments(p)
    p.add_argument("--csv", metavar="FILE", help="where to write the table (default NAME-prolific-review.csv)")
    p.add_argument("--reject-failed-checks", action="store_true",
                   help="reject the submissions the catch-trial rule excludes (FAILED_CHECK; irreversible)")
    p.add_argument("--message", help="the rejection's message to the participant (at least 100 characters)")


def approve_arguments(p: argparse.ArgumentParser) -> None:
    study_arguments(p)
    p.add_argument("--pay", action="store_true",
                   help="approve them (without it: only list them); Prolific pays each one's reward")


def bonus_arguments(p: argparse.ArgumentParser) -> None:
    study_arguments(p)
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--per-point", metavar="P", help="per point of the paid score, e.g. 0.002")
    how.add_argument("--amount", metavar="A", help="the same amount for everyone, e.g. 0.50")
    p.add_argument("--batch", type=_batch, default="score",
                   help="the round of bonuses; each participant is paid at most once per round (score)")
    p.add_argument("--pay", action="store_true", help="pay (without it: show the CSV and the total)")
