"""``leaderid serve`` (the study site) and ``leaderid migrate``; registered by app/cli.py."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]


def _serve(args: argparse.Namespace) -> int:
    from app.server import prepare_only, serve
    from app.settings import get_settings

    settings = get_settings()
    if args.prepare_only:
        return prepare_only(settings, [Path(p) for p in args.study] or None)
    return serve(settings, args.host, args.port, [Path(p) for p in args.study] or None,
                 workers=args.workers, allow_dev=args.dev)


def _migrate(args: argparse.Namespace) -> int:
    from app.settings import get_settings
    from app.storage.migrate import upgrade

    url = get_settings().resolved_database_url()
    upgrade(url, args.revision)
    print(f"database at {url.split('@')[-1]} is at revision {args.revision}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    serve = subparsers.add_parser(
        "serve", help="run the study site (migrates, builds the default study's videos if missing)",
        description="Migrate the database, build missing stimulus sets, start the study site and "
                    "print its links. Settings: LEADERID_DATA_DIR (default ./data), DATABASE_URL "
                    "(PostgreSQL; default SQLite in the data folder), LEADERID_ENV (development | "
                    "production; a study runs in production).")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    serve.add_argument("--study", action="append", default=[], metavar="FILE",
                       help="study definition (TOML/YAML); repeat for several; default: the bundled "
                            "study or LEADERID_STUDY_FILES")
    serve.add_argument("--workers", type=int, default=1,
                       help="server processes (default 1; more only with PostgreSQL)")
    serve.add_argument("--dev", action="store_true",
                       help="allow development mode (LEADERID_ENV unset) on a --host that other "
                            "machines reach; refused without it (a study runs in production mode, "
                            "see the README's Deployment section)")
    serve.add_argument("--prepare-only", action="store_true",
                       help="migrate the database, build every study's missing stimulus set (with its "
                            "[factors], catch trials and clutter) and sync the studies, then exit "
                            "without serving: the videos are ready before the study goes live")
    serve.set_defaults(func=_serve)
    migrate = subparsers.add_parser("migrate", help="bring the study database to the latest schema")
    migrate.add_argument("--revision", default="head", help="target revision (default head)")
    migrate.set_defaults(func=_migrate)
