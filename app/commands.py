"""``leaderid serve`` (the study site), ``leaderid migrate`` and ``leaderid doctor``: arguments and
handlers; app/cli.py declares the tree."""

from __future__ import annotations

import argparse
from pathlib import Path


def serve(args: argparse.Namespace) -> int:
    from app import server
    from app.settings import get_settings

    settings = get_settings()
    if args.prepare_only:
        return server.prepare_only(settings, [Path(p) for p in args.study] or None)
    return server.serve(settings, args.host, args.port, [Path(p) for p in args.study] or None,
                        workers=args.workers, allow_dev=args.dev)


def migrate(args: argparse.Namespace) -> int:
    from app.settings import get_settings
    from app.storage.migrate import upgrade

    url = get_settings().resolved_database_url()
    upgrade(url, args.revision)
    print(f"database at {url.split('@')[-1]} is at revision {args.revision}")
    return 0


def doctor(args: argparse.Namespace) -> int:
    from app.doctor import check, report

    findings = check(workers=args.workers, study_files=[Path(p) for p in args.study] or None,
                     min_free_gb=args.min_free_gb, max_clock_skew_s=args.max_clock_skew)
    print(report(findings))
    return 0 if all(f.ok for f in findings) else 1


def serve_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Migrate the database, build missing stimulus sets, start the study site and "
                     "print its links. Settings: LEADERID_DATA_DIR (default ./data), DATABASE_URL "
                     "(PostgreSQL; default SQLite in the data folder), LEADERID_ENV (development | "
                     "production; a study runs in production).")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--study", action="append", default=[], metavar="FILE",
                   help="study definition (TOML/YAML); repeat for several; default: the bundled "
                        "study or LEADERID_STUDY_FILES")
    p.add_argument("--workers", type=int, default=1,
                   help="server processes (default 1; more only with PostgreSQL)")
    p.add_argument("--dev", action="store_true",
                   help="allow development mode (LEADERID_ENV unset) on a --host that other "
                        "machines reach; refused without it (a study runs in production mode, "
                        "see the README's Deployment section)")
    p.add_argument("--prepare-only", action="store_true",
                   help="migrate the database, build every study's missing stimulus set (with its "
                        "[factors], catch trials and clutter) and sync the studies, then exit "
                        "without serving: the videos are ready before the study goes live")


def migrate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--revision", default="head", help="target revision (default head)")


def doctor_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Check this machine's production configuration (the environment the service "
                     "gets: secrets, LEADERID_PUBLIC_URL, the database and its migrations, Redis, "
                     "the studies' videos, free disk, the clock) and print what to fix. Exit "
                     "status 1 when anything needs fixing.")
    p.add_argument("--workers", type=int, default=1,
                   help="the --workers the site is served with (more than 1 needs PostgreSQL "
                        "and LEADERID_REDIS_URL; default 1)")
    p.add_argument("--study", action="append", default=[], metavar="FILE",
                   help="study definition to check; repeat for several; default: "
                        "LEADERID_STUDY_FILES or the bundled study")
    p.add_argument("--min-free-gb", type=float, default=1.0,
                   help="free disk space the data folder needs, in GB (default 1)")
    p.add_argument("--max-clock-skew", type=float, default=2.0, metavar="SECONDS",
                   help="how far this machine's clock may be from the database server's "
                        "(default 2)")


def backup(args: argparse.Namespace) -> int:
    from app.backup.create import backup as write_backup
    from app.settings import get_settings

    write_backup(get_settings(), Path(args.out), [Path(p) for p in args.study] or None)
    return 0


def restore(args: argparse.Namespace) -> int:
    from app.backup.restore import restore as restore_backup
    from app.settings import get_settings

    restore_backup(get_settings(), Path(args.archive), keep_existing=args.keep_existing_files)
    return 0


def backup_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Write one archive (.tar.gz with a manifest of checksums) of the site while it "
                     "runs: a consistent snapshot of the database (SQLite's online backup, or "
                     "pg_dump for PostgreSQL), the data folder (secrets.json, the stimulus sets) "
                     "and the study files. Same settings as `serve` (LEADERID_DATA_DIR, "
                     "DATABASE_URL, LEADERID_STUDY_FILES).")
    p.add_argument("out", metavar="OUT",
                   help="archive to write (never overwritten), or a folder to write a "
                        "time-stamped leaderid-backup-….tar.gz in")
    p.add_argument("--study", action="append", default=[], metavar="FILE",
                   help="study file to include, as for `serve` (repeat; default: the bundled study "
                        "or LEADERID_STUDY_FILES)")


def restore_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Restore an archive of `leaderid backup` into an empty data folder "
                     "(LEADERID_DATA_DIR) and an empty database (DATABASE_URL, or SQLite in the "
                     "data folder). The archive is checked whole first; on any problem nothing is "
                     "changed.")
    p.add_argument("archive", metavar="ARCHIVE", help="the .tar.gz that `leaderid backup` wrote")
    p.add_argument("--keep-existing-files", action="store_true",
                   help="keep study and stimulus files outside the data folder that exist with "
                        "other content than in the backup (default: refuse)")
