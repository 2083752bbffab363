"""Researcher pages of one study: the live monitor, its power planning and the export downloads.

The power planning is also served as JSON under ``/researcher/api``.

Every route here is under ``/researcher`` and the router itself depends on the researcher sign-in
(``require_researcher``), so a route added later cannot forget it; a request without the sign-in
cookie gets 401. Nothing here changes state (GET only).
"""

from __future__ import annotations

from dataclasses import dataclass
from email.utils import format_datetime
from pathlib import Path
from urllib.parse import quote

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    JSONResponse,
    PlainTextResponse,
    StreamingResponse,
)
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.errors import Conflict, NotFound, Unauthenticated
from app.researcher.landing import signed_in
from app.researcher.monitor import STATUSES
from app.researcher.monitor_cache import Busy
from app.researcher.power_planning import ALPHA, POWER, PowerView, monitor_power
from app.researcher.progress import progress_lines
from app.researcher.snapshot import INLINE_ROWS, MonitorSnapshot
from app.study.store import StudyContext
from app.web.site import Site, get_site

__all__ = ["require_researcher", "router"]

NEED_SIGN_IN = "Researcher pages need a sign-in: open /researcher/sign-in and enter the researcher token."
CSV_FILES = ("trials.csv", "participants.csv", "summary.csv", "condition-tests.csv",
             "data-dictionary.csv")
AI_FILES = ("human-vs-ai.csv", "human-vs-ai-seeds.csv", "human-vs-ai.png")
FILES = (*CSV_FILES, "human-study.png", *AI_FILES, "export.zip")
# Only a within-subjects study has these (its repeated-measures model).
WITHIN_FILES = ("repeated-measures.csv",)
# Only a study with catch trials has this (their results, apart from the conditions').
CATCH_FILES = ("catch.csv",)
MEDIA_TYPES = {".csv": "text/csv; charset=utf-8", ".png": "image/png", ".zip": "application/zip"}
RETRY_AFTER_S = 5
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


@dataclass(frozen=True)
class _Figures:
    """What the power planning reads: the study, and the snapshot's accuracies."""

    study: StudyContext
    snapshot: MonitorSnapshot

    def participant_accuracies(self, exclusions: bool) -> dict[str, list[float]]:
        return self.snapshot.participant_accuracies(exclusions)


async def _snapshot(site: Site, slug: str, max_age_s: float | None = None
                    ) -> tuple[StudyContext, MonitorSnapshot]:
    # The study's context is cached after its first read: a view needs no database read here.
    study = site.registry.peek(slug) or await site.read(lambda session: site.study(session, slug))
    return study, await site.monitor.snapshot(slug, max_age_s)


async def _power(site: Site, study: StudyContext, snapshot: MonitorSnapshot, a: str | None,
                 b: str | None, difference: str | None) -> PowerView:
    """The power planning of the snapshot for the form's fields: the defaults' came with the
    snapshot; other forms are computed once per snapshot, on a thread (scipy's integration takes
    tens of milliseconds under the GIL)."""
    if a is None and b is None and difference is None and snapshot.power_default is not None:
        return snapshot.power_default
    key = (snapshot.folder, a, b, difference)
    found = site.monitor.power.get(key)
    if found is None:
        found = await run_in_threadpool(monitor_power, _Figures(study, snapshot), a, b, difference)
        if len(site.monitor.power) > 64:
            site.monitor.power.clear()
        site.monitor.power[key] = found
    return found


@router.get("/studies/{slug}", name="researcher_study")
async def study_page(slug: str, request: Request, a: str | None = POWER_A,
                     b: str | None = POWER_B, difference: str | None = DIFFERENCE,
                     site: Site = Depends(get_site)) -> Response:
    study, snapshot = await _snapshot(site, slug)
    power = await _power(site, study, snapshot, a, b, difference)
    base = _base_url(site, request)
    code = study.definition.completion.prolific_code
    links = {
        "participant": f"{base}/study/{slug}",
        "prolific": f"{base}/study/{slug}?{PROLIFIC_PARAMS}",
        "prolific_completion": (f"https://app.prolific.com/submissions/complete?cc={quote(code)}"
                                if code else None),
    }
    return site.render(request, "researcher/study.html", {
        "study": None, "participant": None, "m": snapshot, "s": study, "statuses": STATUSES,
        "links": links, "prolific_code": code, "age_s": snapshot.age_s(site.now()),
        "progress": progress_lines(study, snapshot), "refresh_s": round(site.monitor.refresh_after(snapshot), 1),
        "export_max_age_s": site.settings.export_max_age_s,
        "files": (*FILES, *WITHIN_FILES) if study.within else FILES, "slug": slug, "power": power,
        "power_level": POWER, "power_alpha": ALPHA, "recruitment": snapshot.recruitment,
        "inline_rows": INLINE_ROWS},
        422 if power.bad_input else 200)


@router.get("/studies/{slug}/participants", name="researcher_participants")
async def participants_list(slug: str, request: Request, fragment: bool = False,
                            site: Site = Depends(get_site)) -> Response:
    """The monitor's participant list, from the page's snapshot: the table alone with
    ``?fragment=1`` (what the page fetches when the list is unfolded), else a page of its own."""
    study, snapshot = await _snapshot(site, slug)
    if fragment:
        return HTMLResponse(snapshot.participants_html,
                            headers={"X-Snapshot-Age": f"{snapshot.age_s(site.now()):.1f}"})
    return site.render(request, "researcher/participants_page.html", {
        "study": None, "participant": None, "m": snapshot, "s": study, "slug": slug,
        "age_s": snapshot.age_s(site.now())})


@router.get("/api/studies/{slug}/monitor", name="researcher_monitor_json")
async def monitor_json(slug: str, site: Site = Depends(get_site)) -> Response:
    """The monitor's header as JSON: the snapshot's time and age, and per condition its
    participants by status, completed / target and the live accuracy."""
    study, snapshot = await _snapshot(site, slug)
    return JSONResponse({
        "study": slug, "as_of": snapshot.created_at.isoformat(),
        "age_s": round(snapshot.age_s(site.now()), 1), "built_in_s": round(snapshot.took_s, 2),
        "participants": snapshot.n_participants,
        "conditions": [line.as_json() for line in progress_lines(study, snapshot)]})


@router.get("/api/studies/{slug}/power", name="researcher_power")
async def power_json(slug: str, a: str | None = POWER_A, b: str | None = POWER_B,
                     difference: str | None = DIFFERENCE,
                     site: Site = Depends(get_site)) -> Response:
    """The monitor's power planning as JSON: 200 with ``plan`` (or ``plan: null`` and a
    ``message`` while the data cannot give one), 422 ``{"detail": ...}`` for bad input."""
    study, snapshot = await _snapshot(site, slug)
    power = await _power(site, study, snapshot, a, b, difference)
    if power.bad_input:
        return JSONResponse({"detail": power.message}, status_code=422)
    return JSONResponse(power.as_json())


def _busy() -> Response:
    return PlainTextResponse(
        "Two downloads are already running on this server; this one was not started so that the "
        "participants' answers are not slowed. Try again in a few seconds.", status_code=503,
        headers={"Retry-After": str(RETRY_AFTER_S)})


@router.get("/studies/{slug}/export/{name}", name="researcher_export")
async def export_file(slug: str, name: str, site: Site = Depends(get_site)) -> Response:
    if name not in FILES and name not in WITHIN_FILES and name not in CATCH_FILES:
        raise NotFound(f"No export called {name!r}; the files are {', '.join(FILES)} (and "
                       f"{', '.join(WITHIN_FILES)} for a within-subjects study).")
    # The page's figure comes from the page's snapshot; the other files from a recent one.
    figure = name == "human-study.png"
    if not figure:
        try:
            site.monitor.take_download()
        except Busy:
            return _busy()
    try:
        if name in AI_FILES:
            study = await site.read(lambda session: site.study(session, slug))
            try:
                body, media_type = await site.monitor.human_vs_ai(study.slug, name)
            except ValueError as exc:
                raise Conflict(str(exc)) from None
            site.monitor.give_download()  # made whole in memory: its place is free again
            return Response(body, media_type=media_type, headers={
                "Content-Disposition": f'{_disposition(media_type)}; filename="{slug}-{name}"'})
        study, snapshot = await _snapshot(site, slug, None if figure else site.monitor.export_max_age_s)
    except BaseException:
        if not figure:
            site.monitor.give_download()
        raise
    if name not in snapshot.files:
        if not figure:
            site.monitor.give_download()
        if name in CATCH_FILES:
            raise NotFound(f"{name} holds the results of catch trials; study {slug!r} has none "
                           f"(catch_trials = 0).")
        raise NotFound(f"{name} is the repeated-measures model of a within-subjects study; "
                       f"study {slug!r} is between subjects (see condition-tests.csv).")
    path = Path(snapshot.folder) / snapshot.files[name]
    media_type = MEDIA_TYPES.get(path.suffix, "text/csv; charset=utf-8")
    headers = {"Content-Disposition": f'{_disposition(media_type)}; filename="{slug}-{name}"',
               "Content-Length": str(path.stat().st_size),
               "Last-Modified": format_datetime(snapshot.created_at, usegmt=True),
               "X-Snapshot-Age": f"{snapshot.age_s(site.now()):.1f}"}
    if figure:
        return FileResponse(path, media_type=media_type, headers=headers)
    return StreamingResponse(site.monitor.stream(path), media_type=media_type, headers=headers)


def _disposition(media_type: str) -> str:
    return "inline" if media_type == "image/png" else "attachment"
