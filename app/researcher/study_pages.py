"""Researcher pages of one study: the live monitor, its power planning and the export downloads.

The power planning is also served as JSON under ``/researcher/api``.

Every route here is under ``/researcher`` and the router itself depends on the researcher sign-in
(``require_researcher``), so a route added later cannot forget it; a request without the sign-in
cookie gets 401. Nothing here changes state (GET only).
"""

from __future__ import annotations

import io
import zipfile
from urllib.parse import quote

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.errors import Conflict, NotFound, Unauthenticated
from app.researcher.exports import collect
from app.researcher.human_vs_ai import COLUMNS as AI_COLUMNS
from app.researcher.landing import signed_in
from app.researcher.monitor import STATUSES, study_monitor
from app.researcher.power_planning import ALPHA, POWER, monitor_power
from app.researcher.tables import Table, csv_files, data_dictionary, table_csv
from app.web.site import Site, get_site

__all__ = ["require_researcher", "router"]

NEED_SIGN_IN = "Researcher pages need a sign-in: open /researcher/sign-in and enter the researcher token."
CSV_FILES = ("trials.csv", "participants.csv", "summary.csv", "condition-tests.csv",
             "data-dictionary.csv")
FILES = (*CSV_FILES, "human-study.png", "human-vs-ai.csv", "human-vs-ai.png", "export.zip")
# Only a within-subjects study has these (its repeated-measures model).
WITHIN_FILES = ("repeated-measures.csv",)
# Only a study with catch trials has this (their results, apart from the conditions').
CATCH_FILES = ("catch.csv",)
PROLIFIC_PARAMS = "PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"


async def require_researcher(request: Request, site: Site = Depends(get_site)) -> None:
    if not await signed_in(site, request):
        raise Unauthenticated(NEED_SIGN_IN)


router = APIRouter(prefix="/researcher", dependencies=[Depends(require_researcher)])


def _base_url(site: Site, request: Request) -> str:
    return (site.settings.public_url or str(request.base_url)).rstrip("/")


# The power form's fields (GET, so the page's minute refresh keeps them). FastAPI refuses an
# over-long one with a 422 that names it; app.researcher.power_planning checks the content.
POWER_A = Query(None, max_length=200, description="first condition (default: the first)")
POWER_B = Query(None, max_length=200, description="second condition (default: the second)")
DIFFERENCE = Query(None, max_length=200,
                   description="accuracy difference to detect, in percentage points (e.g. 10)")


async def _recruitment(site: Site, slug: str) -> list:
    """The recruitment panel: what the platforms last said, as the prolific/mturk commands left it."""
    from app.researcher.recruitment import recruitment_panel

    return await site.read(lambda session: recruitment_panel(session, site.study(session, slug), site.secret))


@router.get("/studies/{slug}", name="researcher_study")
async def study_page(slug: str, request: Request, a: str | None = POWER_A,
                     b: str | None = POWER_B, difference: str | None = DIFFERENCE,
                     site: Site = Depends(get_site)) -> Response:
    def run(session: Session):  # noqa: ANN202
        return study_monitor(session, site.study(session, slug), site.secret, site.now())

    monitor = await site.read(run)
    power = await run_in_threadpool(monitor_power, monitor.export, a, b, difference)
    base = _base_url(site, request)
    code = monitor.study.definition.completion.prolific_code
    links = {
        "participant": f"{base}/study/{slug}",
        "prolific": f"{base}/study/{slug}?{PROLIFIC_PARAMS}",
        "prolific_completion": (f"https://app.prolific.com/submissions/complete?cc={quote(code)}"
                                if code else None),
    }
    return site.render(request, "researcher/study.html", {
        "study": None, "participant": None, "m": monitor, "statuses": STATUSES, "links": links,
        "prolific_code": code,
        "files": (*FILES, *WITHIN_FILES) if monitor.study.within else FILES, "slug": slug, "power": power,
        "power_level": POWER, "power_alpha": ALPHA, "recruitment": await _recruitment(site, slug)},
        422 if power.bad_input else 200)


@router.get("/api/studies/{slug}/power", name="researcher_power")
async def power_json(slug: str, a: str | None = POWER_A, b: str | None = POWER_B,
                     difference: str | None = DIFFERENCE,
                     site: Site = Depends(get_site)) -> Response:
    """The monitor's power planning as JSON: 200 with ``plan`` (or ``plan: null`` and a
    ``message`` while the data cannot give one), 422 ``{"detail": ...}`` for bad input."""
    def run(session: Session):  # noqa: ANN202
        return collect(session, site.study(session, slug), site.secret, site.now())

    export = await site.read(run)
    power = await run_in_threadpool(monitor_power, export, a, b, difference)
    if power.bad_input:
        return JSONResponse({"detail": power.message}, status_code=422)
    return JSONResponse(power.as_json())


def _export_bytes(site: Site, slug: str, name: str) -> tuple[bytes, str]:
    """The bytes and media type of one download (run off the event loop)."""
    if name in ("human-vs-ai.csv", "human-vs-ai.png"):
        from app.researcher.human_vs_ai import human_vs_ai_png, human_vs_ai_table

        with site.db.read() as session:
            study = site.study(session, slug)
            try:
                table = human_vs_ai_table(session, study, site.secret)
            except ValueError as exc:
                raise Conflict(str(exc)) from None
        if name.endswith(".csv"):
            return table_csv(table).encode(), "text/csv; charset=utf-8"
        return human_vs_ai_png(table, [a for _, a in study.conditions]), "image/png"
    with site.db.read() as session:
        export = collect(session, site.study(session, slug), site.secret, site.now())
    tables = export.tables()
    dictionary = data_dictionary([*tables, Table("human-vs-ai.csv", list(AI_COLUMNS))])
    by_name = {t.name: t for t in [*tables, dictionary]}
    if name in by_name:
        return table_csv(by_name[name]).encode(), "text/csv; charset=utf-8"
    if name in CATCH_FILES:
        raise NotFound(f"{name} holds the results of catch trials; study {slug!r} has none "
                       f"(catch_trials = 0).")
    if name in WITHIN_FILES:
        raise NotFound(f"{name} is the repeated-measures model of a within-subjects study; "
                       f"study {slug!r} is between subjects (see condition-tests.csv).")
    from app.researcher.plots import human_study_png

    png = human_study_png(export)
    if name == "human-study.png":
        return png, "image/png"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as archive:
        for table_name, text in csv_files(tables).items():
            archive.writestr(f"{slug}/{table_name}", text)
        archive.writestr(f"{slug}/human-study.png", png)
    return buf.getvalue(), "application/zip"


@router.get("/studies/{slug}/export/{name}", name="researcher_export")
async def export_file(slug: str, name: str, site: Site = Depends(get_site)) -> Response:
    if name not in FILES and name not in WITHIN_FILES and name not in CATCH_FILES:
        raise NotFound(f"No export called {name!r}; the files are {', '.join(FILES)} (and "
                       f"{', '.join(WITHIN_FILES)} for a within-subjects study).")
    body, media_type = await run_in_threadpool(_export_bytes, site, slug, name)
    disposition = "inline" if media_type == "image/png" else "attachment"
    return Response(body, media_type=media_type,
                    headers={"Content-Disposition": f'{disposition}; filename="{slug}-{name}"'})
