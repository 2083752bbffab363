"""One snapshot of a study's monitor and export files, built away from the participants.

``build_snapshot(database_url, secret, slug, folder)`` runs in the monitor's worker process
(``app.researcher.monitor_cache``): it reads the study once (``app.researcher.exports.collect``, the
tests and the GEE included), writes every export file (the CSV files, the data dictionary, the
figure and ``export.zip``) into ``folder``, and returns the figures the monitor page shows. The page
and the downloads are both read off that one snapshot, so they cannot disagree, and the server
process that answers the participants never runs the statistics (their CPU time and the garbage
they leave would hold its GIL while answers wait).

The recruitment panel is read here too, and the participant list is rendered here (a table of thousands of rows is the costliest part of
the page): the page inserts the fragment as it is, and a view of the monitor reads nothing from
the database, whatever the study's size.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import zipfile
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from app.researcher.gee import GeeContrast
from app.researcher.monitor import STATUSES, ConditionStatus, study_monitor
from app.researcher.results import ConditionSummary

__all__ = ["INLINE_ROWS", "PARTICIPANT_ROWS", "MonitorSnapshot", "build_snapshot",
           "human_vs_ai_bytes", "worker_init"]

# The participant list shows this many (the most recently active); participants.csv has everyone.
PARTICIPANT_ROWS = 500
# A list of at most this many rows comes with the monitor page, unfolded; a longer one is fetched
# (``/researcher/studies/<slug>/participants``) only when the researcher unfolds it, so that a
# view of a large study sends a few kilobytes instead of the whole list.
INLINE_ROWS = 20
ZIP_NAME = "export.zip"

_databases: dict[str, Any] = {}


@dataclass
class MonitorSnapshot:
    slug: str
    created_at: datetime          # the database was read as of this time
    took_s: float                 # how long the snapshot took to build (read, statistics, files)
    folder: str                   # where its export files are
    files: dict[str, str]         # download name -> file name in ``folder``
    conditions: list[ConditionStatus]
    not_consented: dict[str, int]
    summaries: list[ConditionSummary]
    has_exclusions: bool
    catch_rows: list[dict[str, Any]] | None
    contrasts: list[GeeContrast] | None
    # Per exclusion rule applied (False / True): each condition's completed participants'
    # accuracies, what the power planning works from.
    accuracies: dict[bool, dict[str, list[float]]] = field(default_factory=dict)
    participants_html: str = ""   # the participant list's table (the shown rows)
    n_participants: int = 0
    # The power planning of the form's defaults (the page without a query), made by the worker.
    power_default: Any = None
    # The recruitment panel (``app.researcher.recruitment``): what the platforms last said, the
    # bonuses paid, everyone's platform status; read here so that a view reads nothing.
    recruitment: list[Any] = field(default_factory=list)

    @property
    def n_shown(self) -> int:
        """Rows in ``participants_html``: the most recently active, at most PARTICIPANT_ROWS."""
        return min(self.n_participants, PARTICIPANT_ROWS)

    def summary_for(self, sample: str, exclusions: str = "none") -> list[ConditionSummary]:
        return [s for s in self.summaries if s.sample == sample and s.exclusions == exclusions]

    def participant_accuracies(self, exclusions: bool) -> dict[str, list[float]]:
        return self.accuracies[exclusions]

    @property
    def figure_tables(self) -> list[tuple[str, list[ConditionSummary], str]]:
        """(title, rows, id suffix) of each figures table: without exclusions, and with the
        catch-trial rule's exclusions where the study has catch trials."""
        tables = [("Live figures (every stored scored answer)", self.summary_for("all"), "all"),
                  ("Completed participants (the analysis sample)", self.summary_for("completed"),
                   "completed")]
        if self.has_exclusions:
            tables += [("Live figures, with exclusions (catch-trial rule)",
                        self.summary_for("all", "catch"), "all-excluded"),
                       ("Completed participants, with exclusions (catch-trial rule)",
                        self.summary_for("completed", "catch"), "completed-excluded")]
        return tables

    @property
    def balance_gap(self) -> int:
        fills = [c.fill for c in self.conditions]
        return max(fills) - min(fills) if fills else 0

    def age_s(self, now: datetime) -> float:
        return max((now - self.created_at).total_seconds(), 0.0)


def worker_init(nice: int = 19, parent: int | None = None, tied: bool = False) -> None:
    """The worker yields the CPU to the server process (which answers the participants), and ends
    when that process is gone: a server killed mid-snapshot must not leave it behind, busy or
    blocked on a pipe nobody reads. ``parent``: the server's pid (given, since it may be gone
    before the worker gets here). ``tied``: the worker was started by the server's main thread,
    so the kernel can kill it with that thread, which also ends a worker the server had stopped
    (``app.researcher.worker_gate``) when the server was killed."""
    if tied:
        from app.researcher.worker_gate import die_with_parent

        die_with_parent()
    if nice:
        with contextlib.suppress(OSError):
            os.nice(nice)
    parent = os.getppid() if parent is None else parent

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _database(url: str) -> Any:
    from app.storage.db import Database

    if url not in _databases:
        _databases[url] = Database(url, pool_size=1, max_overflow=1)
    return _databases[url]


def _study(session: Any, slug: str) -> Any:
    from sqlalchemy import select

    from app.storage.models import Study
    from app.study.store import StudyContext

    row = session.scalar(select(Study).where(Study.slug == slug))
    if row is None:
        raise LookupError(slug)
    return StudyContext.from_row(row)


def _participants_html(monitor: Any) -> str:
    from jinja2 import Environment, FileSystemLoader, select_autoescape

    from app.paths import TEMPLATES_DIR

    env = Environment(loader=FileSystemLoader(str(TEMPLATES_DIR)),
                      autoescape=select_autoescape(["html"]))
    return env.get_template("researcher/participants.html").render(
        m=monitor, shown=monitor.participants[:PARTICIPANT_ROWS], statuses=STATUSES)


def _write_files(export: Any, folder: Path) -> dict[str, str]:
    """Every file of the download list into ``folder`` (each written whole, then renamed)."""
    from app.researcher.ai_seeds import FILE as SEEDS_FILE
    from app.researcher.columns import AI_SEED_COLUMNS
    from app.researcher.human_vs_ai import COLUMNS as AI_COLUMNS
    from app.researcher.plots import human_study_png
    from app.researcher.tables import Table, data_dictionary, table_csv

    folder.mkdir(parents=True, exist_ok=True)
    tables = export.tables()
    dictionary = data_dictionary([*tables, Table("human-vs-ai.csv", list(AI_COLUMNS)),
                                  Table(SEEDS_FILE, list(AI_SEED_COLUMNS))])
    files: dict[str, str] = {}
    for table in [*tables, dictionary]:
        (folder / table.name).write_text(table_csv(table), encoding="utf-8")
        files[table.name] = table.name
    (folder / "human-study.png").write_bytes(human_study_png(export))
    files["human-study.png"] = "human-study.png"
    # The zip holds the tables, the plain data dictionary (as `leaderid export` writes it) and
    # the figure; it is written from the files on disk, one at a time.
    slug = export.study.slug
    plain = data_dictionary(tables)
    (folder / ".zip-dictionary.csv").write_text(table_csv(plain), encoding="utf-8")
    part = folder / f".{ZIP_NAME}.part"
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as archive:
        for table in tables:
            archive.write(folder / table.name, f"{slug}/{table.name}")
        archive.write(folder / ".zip-dictionary.csv", f"{slug}/data-dictionary.csv")
        archive.write(folder / "human-study.png", f"{slug}/human-study.png")
    os.replace(part, folder / ZIP_NAME)
    files[ZIP_NAME] = ZIP_NAME
    return files


def build_snapshot(database_url: str, secret: str, slug: str, folder: str) -> MonitorSnapshot:
    """Read the study, compute everything, write the files; the monitor's figures."""
    from app.researcher.power_planning import accuracies_by_condition, monitor_power
    from app.researcher.recruitment import recruitment_panel
    from app.storage.models import utcnow

    started = time.perf_counter()
    now = utcnow()
    db = _database(database_url)
    with db.read() as session:
        study = _study(session, slug)
        monitor = study_monitor(session, study, secret, now)
        recruitment = recruitment_panel(session, study, secret)
    export = monitor.export
    files = _write_files(export, Path(folder))
    catch = export.catch.dicts() if export.catch is not None else None
    return MonitorSnapshot(
        slug=slug, created_at=now, took_s=time.perf_counter() - started, folder=folder,
        files=files, conditions=monitor.conditions, not_consented=monitor.not_consented,
        summaries=export.summaries, has_exclusions=export.has_exclusions, catch_rows=catch,
        contrasts=export.contrasts,
        accuracies={flag: accuracies_by_condition(export, flag) for flag in (False, True)},
        participants_html=_participants_html(monitor), n_participants=len(monitor.participants),
        power_default=monitor_power(export, None, None, None), recruitment=recruitment)


def human_vs_ai_bytes(database_url: str, secret: str, slug: str, name: str) -> tuple[bytes, str]:
    """``human-vs-ai.csv`` / ``human-vs-ai-seeds.csv`` / ``.png`` (every stimulus rolled out again:
    torch, in the worker); a ValueError says why it cannot be made."""
    from app.researcher.ai_seeds import FILE as SEEDS_FILE
    from app.researcher.human_vs_ai import human_vs_ai_png, human_vs_ai_tables
    from app.researcher.tables import table_csv

    db = _database(database_url)
    with db.read() as session:
        study = _study(session, slug)
        table, seeds = human_vs_ai_tables(session, study, secret)
    if name.endswith(".csv"):
        return table_csv(seeds if name == SEEDS_FILE else table).encode(), "text/csv; charset=utf-8"
    return human_vs_ai_png(table, [a for _, a in study.conditions], seeds), "image/png"
