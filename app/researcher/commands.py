"""``leaderid export`` and ``leaderid mturk …``: the researcher's commands (arguments and handlers).

Both read the study database of the settings (``LEADERID_DATA_DIR``, ``DATABASE_URL``) and the same
secret as the site, so the pseudonyms in the files equal those on the researcher pages.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

BATCH = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@contextmanager
def _study(slug: str) -> Iterator[tuple[Any, Any, Any]]:
    """(settings, session, study context) of ``slug``, in a read transaction."""
    from app.researcher.study_lookup import open_study

    with open_study(slug) as (settings, db, study, _), db.read() as session:
        yield settings, session, study


def export(args: argparse.Namespace) -> int:
    from app.researcher.exports import collect, write_export
    from app.storage.models import utcnow

    if args.out is None and args.bundle is None:
        raise ValueError("say where to write: --out DIR (the files), --bundle ARCHIVE (one .zip, "
                         ".tar.gz or .tgz archive), or both")
    bundle = None
    if args.bundle is not None:
        from app.researcher.bundle import archive_kind

        bundle = Path(args.bundle)
        archive_kind(bundle)  # a wrong name fails before the database is read
        if bundle.is_dir():
            raise ValueError(f"--bundle {args.bundle!r} is a folder; give the archive's file name, "
                             f"e.g. {bundle / (args.study + '-bundle.zip')}")
    elif args.study_file:
        raise ValueError("--study-file goes with --bundle (it names the study file to put in it)")
    study_files = [Path(p) for p in args.study_file]
    for path in study_files:
        from app.study.definition import load_study_definition

        if load_study_definition(path).name != args.study:
            raise ValueError(f"--study-file {str(path)!r} defines the study "
                             f"{load_study_definition(path).name!r}, not {args.study!r}")
    with _study(args.study) as (settings, session, study):
        export = collect(session, study, settings.secret(), utcnow())
        ai_table = seeds_table = None
        ai_error = None
        if not args.no_ai:
            from app.researcher.human_vs_ai import human_vs_ai_tables

            try:
                ai_table, seeds_table = human_vs_ai_tables(session, study, settings.secret(), progress=True)
            except ValueError as exc:
                ai_error = exc
        if bundle is not None:
            from app.researcher.bundle import probe_record_files, read_stimulus_files
            from app.researcher.records import manifest_path_of

            stimulus_files = read_stimulus_files(session, study)
            records = probe_record_files(session, study, settings.secret())
            manifest = manifest_path_of(session, study)
    extra = [ai_table, seeds_table] if ai_table else []
    figures: dict[str, bytes] = {}
    if not args.no_plots:
        from app.researcher.plots import human_study_png

        figures["human-study.png"] = human_study_png(export)
        if ai_table is not None:
            from app.researcher.human_vs_ai import human_vs_ai_png

            figures["human-vs-ai.png"] = human_vs_ai_png(ai_table, [a for _, a in study.conditions], seeds_table)
    written = []
    if args.out is not None:
        out = Path(args.out)
        written = write_export(export, out, extra=extra, plots=False)
        for name, data in figures.items():
            (out / name).write_bytes(data)
            written.append(out / name)
    if bundle is not None:
        from app.researcher.bundle import write_bundle

        made = write_bundle(bundle, export, stimulus_files, manifest_path=manifest,
                            study_files=[*study_files, *settings.study_files], extra=extra,
                            figures=figures, records=records)
        written.append(made.path)
    print(f"study {study.slug!r}: {len(export.participants.rows)} participants, "
          f"{len(export.trials.rows)} answers")
    variants = ("none", "catch") if export.has_exclusions else ("none",)
    for exclusions in variants:
        if len(variants) > 1:
            print("  without exclusions:" if exclusions == "none" else
                  f"  with exclusions (exclude_if_catch_failed = {study.definition.catch_rule}):")
        for s in export.summary_for("completed", exclusions):
            acc = "–" if s.accuracy.value is None else (
                f"{100 * s.accuracy.value:.1f}% [{100 * s.accuracy.low:.1f}, {100 * s.accuracy.high:.1f}]")
            score = "–" if s.score.value is None else f"{s.score.value:.1f}"
            print(f"  {s.condition:>14}: {s.participants} completed, {s.answers} scored answers, "
                  f"accuracy {acc}, mean score {score}")
    for c in export.contrasts or []:  # within subjects: the repeated-measures model
        fit = ("–" if c.odds_ratio is None else
               f"OR {c.odds_ratio:.3g} [{c.or_low or float('nan'):.3g}, {c.or_high or float('nan'):.3g}], "
               f"p {c.p_value if c.p_value is not None else float('nan'):.3g}")
        print(f"  GEE {c.comparison} (exclusions {c.exclusions}): {fit}"
              f"{'; ' + c.note if c.note else ''}")
    if export.catch is not None:
        overall = next(r for r in export.catch.dicts() if r["sample"] == "completed" and r["condition"] == "all")
        print(f"  catch trials: {overall['catch_correct']} of {overall['catch_answers']} right; "
              f"{overall['excluded']} completed participants excluded (catch.csv)")
    for path in written:
        print(f"wrote {path}")
    if ai_error is not None:
        raise ValueError(f"{ai_error}\nThe other files are written; human-vs-ai.csv and human-vs-ai-seeds.csv are not. Pass "
                         f"--no-ai to export without the AI comparison.")
    return 0


# ---------------------------------------------------------------------------------- mturk

def _client(args: argparse.Namespace) -> Any:
    from app.researcher.mturk import make_client

    return make_client(args.sandbox, args.profile)


def _where(args: argparse.Namespace) -> str:
    return "the MTurk SANDBOX" if args.sandbox else "LIVE MTurk (real money)"


def _batch(value: str) -> str:
    if not BATCH.match(value):
        raise argparse.ArgumentTypeError("a batch label is 1-64 letters, digits, '.', '_' or '-'")
    return value


def mturk_create_hit(args: argparse.Namespace) -> int:
    from app.researcher.mturk import create_hit
    from app.researcher.mturk_hit import HitSpec, estimated_cost, parse_money

    spec = HitSpec(
        url=args.url, reward=parse_money(args.reward, "--reward"), assignments=args.assignments,
        title=args.title, description=args.description, keywords=args.keywords,
        lifetime_s=int(args.lifetime_hours * 3600), duration_s=int(args.duration_minutes * 60),
        auto_approve_s=int(args.auto_approve_hours * 3600), frame_height=args.frame_height,
        min_approval=args.min_approval, country=None if args.country.lower() == "any" else args.country,
        batch=args.batch)
    with _study(args.study) as (_, _, study):
        spec = replace(spec, title=spec.title or study.title,
                       description=spec.description or study.definition.description)
        hit = create_hit(_client(args), study, spec, args.sandbox, args.exclude_study)
    print(f"created HIT {hit['HITId']} on {_where(args)}: {spec.assignments} assignments at "
          f"${spec.reward} (about ${estimated_cost(spec)} with MTurk's fee)")
    print(f"  request token : {hit['UniqueRequestToken']} (batch {spec.batch!r})")
    print(f"  worker link   : {hit['WorkerLink']}")
    print(f"  study URL     : {spec.url}")
    return 0


def _views(args: argparse.Namespace, session: Any, study: Any) -> tuple[Any, list]:
    from app.researcher.mturk import list_assignments

    client = _client(args)
    return client, list_assignments(client, session, study)


def mturk_list(args: argparse.Namespace) -> int:
    from app.researcher.mturk import list_assignments, study_hits

    with _study(args.study) as (_, session, study):
        client = _client(args)
        hits = study_hits(client, study.slug)
        views = list_assignments(client, session, study, hits)
    print(f"{len(hits)} HIT(s) of study {study.slug!r} on {_where(args)}")
    for h in hits:
        print(f"  HIT {h['HITId']} [{h.get('HITStatus')}] {h.get('RequesterAnnotation')}: "
              f"{h.get('MaxAssignments')} assignments, {h.get('NumberOfAssignmentsAvailable')} "
              f"available, {h.get('NumberOfAssignmentsPending')} in progress, "
              f"{h.get('NumberOfAssignmentsCompleted')} submitted")
    for v in views:
        check = "verified" if v.verified else (
            "NOT IN DATABASE" if v.db_status is None else f"database: {v.db_status}, code "
            f"{'matches' if v.submitted_code == v.db_code else 'DIFFERS'}")
        print(f"    {v.assignment_id} worker {v.worker_id} {v.status:<9} score {v.score} ({check})")
    return 0


def mturk_approve(args: argparse.Namespace) -> int:
    from app.researcher.mturk import approve

    with _study(args.study) as (_, session, study):
        client, views = _views(args, session, study)
        done, skipped = approve(client, views, args.assignment, args.feedback, not args.pay)
    verb = "approved" if args.pay else "would approve"
    print(f"{verb} {len(done)} assignment(s) on {_where(args)}")
    for a in done:
        print(f"  {verb} {a}")
    for line in skipped:
        print(f"  skipped {line}")
    return 0


def _mturk_reconciled(args: argparse.Namespace, settings: Any, db: Any, study: Any) -> tuple:
    """(client, reconciled rows, assignment → worker) of the study's assignments; each
    participant's assignment status is kept for the monitor."""
    from app.researcher.mturk import list_assignments
    from app.researcher.mturk_review import reconcile_assignments
    from app.researcher.reconcile import record_statuses
    from app.researcher.recruitment import record_snapshot, status_counts
    from app.storage.models import utcnow

    client = _client(args)
    with db.write() as session:
        views = list_assignments(client, session, study)
        rows = reconcile_assignments(session, study, settings.secret(), views)
        record_statuses(session, study, rows, utcnow(), platform="mturk")
        record_snapshot(session, study, "mturk", {"endpoint": _where(args), "counts": status_counts(
            [{"status": v.status} for v in views])})
    return client, rows, {v.assignment_id: v.worker_id for v in views}


def mturk_review(args: argparse.Namespace) -> int:
    from app.researcher.reconcile import print_table, write_csv
    from app.researcher.study_lookup import open_study

    with open_study(args.study) as (settings, db, study, _):
        _, rows, _ = _mturk_reconciled(args, settings, db, study)
    print(f"assignments of study {study.slug!r} on {_where(args)}")
    print_table(rows)
    print(f"wrote {write_csv(rows, Path(args.csv or f'{study.slug}-mturk-review.csv'))}")
    return 0


def mturk_bonus(args: argparse.Namespace) -> int:
    from app.researcher.ledger import parse_rate
    from app.researcher.mturk_review import pay_recorded
    from app.researcher.study_lookup import open_study

    amount = parse_rate(args.amount, "--amount") if args.amount else None
    per_point = parse_rate(args.per_point, "--per-point") if args.per_point else None
    with open_study(args.study) as (settings, db, study, _):
        client, rows, workers = _mturk_reconciled(args, settings, db, study)
        if args.assignment:
            rows = [r for r in rows if r.recipient in set(args.assignment)]
        run = pay_recorded(client, db, study, rows, workers, reason=args.reason, amount=amount,
                           per_point=per_point, label=args.batch, pay=args.pay)
    verb = "paid" if args.pay else "would pay"
    shown = run.sent if args.pay else [(o.recipient, o.amount) for o in run.new]
    print(f"{verb} {len(shown)} bonus(es), ${sum((v for _, v in shown), start=0)} in all, on "
          f"{_where(args)} (round {args.batch!r}; recorded in the database)")
    for a, v in shown:
        print(f"  {verb} ${v} to {a}")
    for a in run.already:
        print(f"  {a}: MTurk already holds its bonus; recorded as paid, not sent again")
    for line in run.skipped:
        print(f"  skipped {line}")
    if not args.pay:
        print("dry run: no money moved; --pay pays these bonuses")
    return 0


def mturk_block_repeat(args: argparse.Namespace) -> int:
    from app.researcher.mturk import block_repeat

    with _study(args.study) as (_, session, study):
        qid, workers = block_repeat(_client(args), session, study, args.sandbox)
    print(f"qualification {qid} granted to {len(workers)} worker(s) of study {study.slug!r} on "
          f"{_where(args)}; HITs of this study require it not to exist, so they cannot take part again")
    return 0


def export_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Write trials.csv, participants.csv, summary.csv, condition-tests.csv, "
                     "repeated-measures.csv (within-subjects studies), data-dictionary.csv, human-study.png and (unless --no-ai) human-vs-ai.csv/.png and human-vs-ai-seeds.csv "
                     "into DIR, from the database of the settings (LEADERID_DATA_DIR, DATABASE_URL). "
                     "--bundle ARCHIVE writes them into one archive with the study's definition, "
                     "the stimulus manifest, the SHA-256 of every video and poster served, the "
                     "code version and the bundled artifacts' metrics.json.")
    p.add_argument("--study", required=True, metavar="NAME", help="the study's name (URL slug)")
    p.add_argument("--out", metavar="DIR", help="folder to write (created)")
    p.add_argument("--bundle", metavar="ARCHIVE",
                   help="also (or instead) write a reproducible study bundle: a file ending "
                        "in .zip, .tar.gz or .tgz (replaced if it exists)")
    p.add_argument("--study-file", action="append", default=[], metavar="FILE",
                   help="the study file to put in the bundle, when the site was started with "
                        "`serve --study FILE` (default: the one of LEADERID_STUDY_FILES that "
                        "defines the study)")
    p.add_argument("--no-ai", action="store_true",
                   help="skip the human-vs-AI comparison (it re-rolls every stimulus)")
    p.add_argument("--no-plots", action="store_true", help="CSV files only")


def mturk_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Requester commands through boto3. Credentials come from the standard AWS "
                     "configuration (AWS_ACCESS_KEY_ID/AWS_SECRET_ACCESS_KEY, ~/.aws, AWS_PROFILE).")


def mturk_study_arguments(p: argparse.ArgumentParser) -> None:
    """What every ``mturk`` action takes: the study and the MTurk endpoint."""
    p.add_argument("--study", required=True, metavar="NAME", help="the study's name (URL slug)")
    p.add_argument("--sandbox", action="store_true",
                   help="use the requester sandbox (https://mturk-requester-sandbox.us-east-1.amazonaws.com)")
    p.add_argument("--profile", help="AWS profile (default: the standard configuration)")


def mturk_create_hit_arguments(p: argparse.ArgumentParser) -> None:
    mturk_study_arguments(p)
    p.add_argument("--url", required=True,
                   help="the study's public participant link, https://HOST/study/NAME")
    p.add_argument("--reward", required=True, help="dollars per assignment, e.g. 5.00")
    p.add_argument("--assignments", required=True, type=int, help="number of workers")
    p.add_argument("--title", default="", help="default: the study's title")
    p.add_argument("--description", default="", help="default: the study's description")
    p.add_argument("--keywords", default="research, study, robots, video")
    p.add_argument("--lifetime-hours", type=float, default=72.0, help="how long it is listed (72)")
    p.add_argument("--duration-minutes", type=float, default=60.0,
                   help="time a worker has for it (60)")
    p.add_argument("--auto-approve-hours", type=float, default=72.0,
                   help="submitted work is approved automatically after this (72)")
    p.add_argument("--frame-height", type=int, default=0, help="pixels; 0 fills the window")
    p.add_argument("--min-approval", type=int, default=95,
                   help="required approval rate in %% (95; 0 for none)")
    p.add_argument("--country", default="US", help="required locale (US; 'any' for none)")
    p.add_argument("--exclude-study", action="append", default=[], metavar="NAME",
                   help="also keep out workers of this study (after its block-repeat)")
    p.add_argument("--batch", type=_batch, default="1",
                   help="label of this HIT; the same command with the same batch never posts "
                        "a second HIT (default 1)")


def mturk_approve_arguments(p: argparse.ArgumentParser) -> None:
    mturk_study_arguments(p)
    p.add_argument("--assignment", action="append", default=[], metavar="ID",
                   help="approve exactly these (repeat); default: every verified completion")
    p.add_argument("--feedback", help="message to the workers")
    p.add_argument("--pay", action="store_true",
                   help="approve them, which pays their reward (without it: show what would be approved)")


def mturk_bonus_arguments(p: argparse.ArgumentParser) -> None:
    mturk_study_arguments(p)
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--amount", help="dollars per assignment")
    how.add_argument("--per-point", help="dollars per point of the worker's score, e.g. 0.001")
    p.add_argument("--reason", required=True, help="shown to the worker")
    p.add_argument("--assignment", action="append", default=[], metavar="ID",
                   help="only these (repeat), if verified; default: every verified completion")
    p.add_argument("--batch", type=_batch, default="1",
                   help="label of this round of bonuses; an assignment is paid once per label")
    p.add_argument("--pay", action="store_true", help="pay (without it: show what would be paid)")


def mturk_review_arguments(p: argparse.ArgumentParser) -> None:
    mturk_study_arguments(p)
    p.add_argument("--csv", metavar="FILE", help="where to write the table (default NAME-mturk-review.csv)")
