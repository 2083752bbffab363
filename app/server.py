"""What ``leaderid serve`` does before and while serving: migrate, make sure every study has its
stimulus set (building the default one from the bundled controllers when missing), put the studies
in the database, print the links, run uvicorn."""

from __future__ import annotations

import ipaddress
import logging
import os
import secrets
import sys
from pathlib import Path
from urllib.parse import urlencode

from app.participant.entry import PROLIFIC_KEYS
from app.settings import Settings
from app.storage.db import Database
from app.storage.migrate import upgrade
from app.study.definition import StudyDefinition, load_study_definition
from app.study.seeds import study_seed
from app.study.stimulus_set import StimulusSet, load_stimulus_set
from app.study.store import StudyContext, sync_study

__all__ = ["check_exposure", "ensure_stimuli", "is_loopback", "links", "prepare", "prepare_only",
           "serve"]

# "auto" conditions: the algorithms of the authors' human study, those bundled right now, in the
# paper's order. (random is no condition; cotrained, the follow-up's stage 4, can be listed by name.)
AUTO_CONDITIONS = ("scripted_pd", "zheng", "naive", "ours")
# A participant's browser is idle for several seconds between requests (watching, choosing); with
# uvicorn's 5-s default the server would close connections just as the next request goes out.
KEEP_ALIVE_S = 75
# Seconds a worker process of ``--workers N`` may take to answer uvicorn's health check.
WORKER_HEALTHCHECK_S = 60


def default_algorithms() -> list[str]:
    from training.controllers import available_controllers

    available = set(available_controllers())
    names = [n for n in AUTO_CONDITIONS if n in available]
    if not names:
        raise ValueError(f"none of the study's controllers ({', '.join(AUTO_CONDITIONS)}) is "
                         f"available to build the videos; available: {', '.join(sorted(available))}")
    return names


def ensure_stimuli(definition: StudyDefinition, settings: Settings, progress: bool = True) -> StimulusSet:
    """The study's stimulus set, built with ``training.render.stimuli.build_stimulus_set`` if missing."""
    root = definition.stimuli_dir(settings.stimuli_dir())
    if not (root / "manifest.json").is_file():
        algorithms = (default_algorithms() if definition.conditions == "auto"
                      else list(definition.conditions))
        from training.render.stimuli import build_stimulus_set

        print(f"Building the videos of study {definition.name!r} ({', '.join(algorithms)}) in "
              f"{root}; this happens once.", flush=True)
        seed = definition.seed
        if seed is None:
            seed = study_seed(settings.data_dir, definition.name)
        else:
            print(f"Warning: study {definition.name!r} gives seed = {seed}; anyone who can read "
                  f"the study file can recompute its leaders. Remove it for a secret seed.")
        # With [factors], every combination's videos (and catch videos) with its own settings.
        specs = definition.video_specs(algorithms) if definition.factors.varied else None
        build_stimulus_set(
            root, algorithms, demos=definition.demos,
            trials=definition.pool_for(definition.condition_count(len(algorithms))),
            n_agents=definition.n_agents, seed=seed, size=definition.video.size,
            seconds=definition.video.seconds, fps=definition.video.fps,
            formats=tuple(definition.video.formats), progress=progress,
            clutter=definition.video.clutter, catch=definition.catch_trials,
            conditions=[c.as_dict() for c in specs] if specs else None)
    return load_stimulus_set(root)


def prepare(settings: Settings, study_files: list[Path] | None = None,
            progress: bool = True) -> tuple[Database, list[StudyDefinition]]:
    """Migrate the database and sync every study; returns the database and the definitions."""
    url = settings.resolved_database_url()
    upgrade(url)
    db = Database(url, pool_size=settings.db_pool_size, max_overflow=settings.db_max_overflow)
    definitions = [load_study_definition(p) for p in (study_files or settings.study_files)]
    names = [d.name for d in definitions]
    if len(set(names)) != len(names):
        raise ValueError(f"two study files use the same name: {', '.join(names)}")
    for definition in definitions:
        if definition.controllers:  # your own controllers: checked before anything is built
            from app.study.artifacts import check_team_controllers

            check_team_controllers(tuple(definition.controllers))
        stimuli = ensure_stimuli(definition, settings, progress)
        with db.write() as session:
            context = StudyContext.from_row(sync_study(session, definition, stimuli, settings.data_dir))
        _prepare_illustration(settings, db, context)
    return db, definitions


def _prepare_illustration(settings: Settings, db: Database, study: StudyContext) -> None:
    """Make the instructions' picture now, so that the first participant does not wait for it."""
    from app.participant.illustration import (
        illustration_file,
        illustration_source,
        make_illustration,
    )

    with db.read() as session:
        found = illustration_source(session, study)
    if found is None:
        return
    try:
        make_illustration(found[0], illustration_file(settings.data_dir, study.slug, found[1]))
    except Exception as exc:  # noqa: BLE001 - the page falls back to trying again, then no picture
        logging.getLogger("leaderid.server").warning(
            "could not make the instructions picture of study %s: %s", study.slug, exc)


def links(base: str, definition: StudyDefinition) -> dict[str, str]:
    study = f"{base}/study/{definition.name}"
    mturk = urlencode({"assignmentId": "TEST" + secrets.token_hex(6).upper(),
                       "hitId": "TESTHIT" + secrets.token_hex(4).upper(),
                       "workerId": "TESTWORKER" + secrets.token_hex(4).upper(),
                       "turkSubmitTo": "https://workersandbox.mturk.com"})
    prolific = urlencode({"PROLIFIC_PID": secrets.token_hex(12), "STUDY_ID": "test",
                          "SESSION_ID": secrets.token_hex(6)})
    # What the researcher gives Prolific as the study URL: Prolific replaces each {{%KEY%}} with
    # the participant's, study's and session's ids. (The test link above has made-up ids: given
    # to Prolific, every participant would arrive as the same made-up person.)
    placeholders = "&".join(f"{key}={{{{%{key}%}}}}" for key in PROLIFIC_KEYS)
    return {"participant": study, "mturk": f"{study}?{mturk}", "prolific": f"{study}?{prolific}",
            "prolific_study_url": f"{study}?{placeholders}",
            "mturk_preview": f"{study}?assignmentId=ASSIGNMENT_ID_NOT_AVAILABLE&hitId=TESTHIT"}


def is_loopback(host: str) -> bool:
    """Whether ``host`` is reachable only from this machine (``localhost``, 127.0.0.0/8, ::1)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: whatever it resolves to, it was given to be reached


DEV_EXPOSED = """
!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!
!! WARNING: the study site is in DEVELOPMENT mode and listens on {host}, which other
!! machines can reach. Development mode serves the API schema (/openapi.json), uses the
!! generated secret key and researcher token from {data}, and accepts completion forms
!! for local test pages. Do not recruit participants with it: set LEADERID_ENV=production
!! with your own LEADERID_SECRET_KEY and LEADERID_RESEARCHER_TOKEN (README, "Deployment").
!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!
"""


def check_exposure(settings: Settings, host: str, allow_dev: bool) -> str | None:
    """Refuse development mode on an address other machines reach, unless ``--dev`` says it is
    meant; then return the warning to print (None when there is nothing to warn about)."""
    if not settings.is_development or is_loopback(host):
        return None
    if not allow_dev:
        raise ValueError(
            f"refusing to serve development mode on {host}, where other machines can reach it "
            f"(development serves /openapi.json and uses generated secrets). For a study, run "
            f"production: LEADERID_ENV=production with LEADERID_SECRET_KEY and "
            f"LEADERID_RESEARCHER_TOKEN set (README, \"Deployment\"). To try the development "
            f"site from another machine anyway, add --dev.")
    return DEV_EXPOSED.format(host=host, data=settings.data_dir.resolve())


def prepare_only(settings: Settings, study_files: list[Path] | None = None) -> int:
    """``leaderid serve --prepare-only``: what the start does before serving, then exit."""
    db, definitions = prepare(settings, study_files)
    for definition in definitions:
        root = definition.stimuli_dir(settings.stimuli_dir())
        stimuli = load_stimulus_set(root)
        print(f"Study {definition.name!r}: {len(stimuli.entries)} stimuli ready at {root}")
    print(f"database: {db.dialect}, data folder: {settings.data_dir.resolve()}; start it with the same "
          f"command without --prepare-only")
    db.dispose()
    return 0


def serve(settings: Settings, host: str, port: int, study_files: list[Path] | None = None,
          workers: int = 1, allow_dev: bool = False) -> int:
    """Serve until Ctrl+C. With ``workers`` > 1 uvicorn runs that many processes, each building
    the app from the environment's settings (meant for PostgreSQL; SQLite serialises writers).
    Development mode on a non-loopback ``host`` is refused unless ``allow_dev`` (``--dev``)."""
    import uvicorn

    from app.logs import freeze_startup_objects, setup_logging
    from app.web.main import create_app

    if workers < 1:
        raise ValueError(f"--workers must be at least 1 (got {workers})")
    warning = check_exposure(settings, host, allow_dev)
    log_path = setup_logging(settings)
    db, definitions = prepare(settings, study_files)
    logging.getLogger("leaderid.server").info(
        "serving %s on %s:%s (%s)", ", ".join(d.name for d in definitions), host, port, db.dialect)
    shown_host = "localhost" if host in ("0.0.0.0", "::", "") else host
    base = (settings.public_url or f"http://{shown_host}:{port}").rstrip("/")
    out = sys.stdout
    print(f"\nleaderid study site — database: {db.dialect}, data folder: {settings.data_dir.resolve()}"
          f", log: {log_path.resolve()}", file=out)
    for definition in definitions:
        found = links(base, definition)
        print(f"\nStudy {definition.name!r} ({definition.title})", file=out)
        print(f"  participant link : {found['participant']}", file=out)
        print(f"  MTurk test link  : {found['mturk']}", file=out)
        print(f"  MTurk preview    : {found['mturk_preview']}", file=out)
        print(f"  Prolific test    : {found['prolific']}", file=out)
        print("                     (a test link with made-up ids: open it yourself; never give "
              "it to Prolific)", file=out)
        print(f"  Prolific study URL (give Prolific this one; it fills in each {{{{%…%}}}}):\n"
              f"                     {found['prolific_study_url']}", file=out)
        code = definition.completion.prolific_code
        print(f"  Prolific code    : {code} (the end page sends Prolific participants back with it)"
              if code else "  Prolific code    : none; set [completion] prolific_code to your "
              "Prolific study's completion code, or its participants get no way back", file=out)
    app = create_app(settings, db)
    print(f"\n{app.state.researcher_help(base)}", file=out)
    if warning:
        logging.getLogger("leaderid.server").warning(
            "development mode on %s, reachable from other machines (--dev)", host)
        out.flush()
        print(warning, file=sys.stderr, flush=True)
    print("\nPress Ctrl+C to stop.\n", file=out, flush=True)
    if workers == 1:
        freeze_startup_objects()
        uvicorn.run(app, host=host, port=port, log_level="warning", proxy_headers=True,
                    timeout_keep_alive=KEEP_ALIVE_S)
        return 0
    db.dispose()
    # The worker processes read the same settings from the environment.
    os.environ["LEADERID_DATA_DIR"] = str(settings.data_dir)
    if settings.database_url:
        os.environ["DATABASE_URL"] = settings.database_url
    uvicorn.run("app.web.main:create_app", factory=True, host=host, port=port, workers=workers,
                log_level="warning", proxy_headers=True, timeout_keep_alive=KEEP_ALIVE_S,
                **_worker_healthcheck(uvicorn))
    return 0


def _worker_healthcheck(uvicorn) -> dict[str, int]:  # noqa: ANN001
    """uvicorn kills a worker that does not answer its health check within 5 s and starts
    another. A worker still importing the app (torch among it) on a busy machine can miss that,
    and so can each one started in its place: the site never answers, and nothing says why (the
    restarts are logged below the warning level). Give the workers longer, where uvicorn (0.37
    and later) lets us."""
    import inspect

    if "timeout_worker_healthcheck" in inspect.signature(uvicorn.Config).parameters:
        return {"timeout_worker_healthcheck": WORKER_HEALTHCHECK_S}
    return {}
