"""The researcher's download of one probe trial's record (``.npz``, ``app.probe.storage``).

``/researcher/studies/{slug}/probe/{participant_id}/{trial_index}.npz``: the participant by the
pseudonym the exports use and the trial by its ``trial_index`` (the ``probe_record`` column of
``trials.csv`` is this address). ``/researcher/probe/stats``: this process's loop figures
(``ProbeLoop.stats``). Researchers only (the router's sign-in dependency).
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Request
from fastapi.responses import FileResponse
from sqlalchemy import select

from app.errors import NotFound
from app.participant.trials import trial_mode
from app.probe.storage import record_path
from app.researcher.study_pages import require_researcher
from app.security import pseudonym
from app.storage.models import Participant, Trial
from app.web.site import Site, get_site

__all__ = ["router"]

router = APIRouter(prefix="/researcher", dependencies=[Depends(require_researcher)])
PID = Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")


@router.get("/probe/stats")
async def probe_stats(request: Request, min_runs: int = Query(0, ge=0, le=100_000)) -> dict:
    """This server process's probe loop: step durations, late frames, its CPU time."""
    return request.app.state.probe.stats(min_runs)


@router.get("/studies/{slug}/probe/{participant_id}/{trial_index}.npz")
async def probe_record(slug: str, trial_index: int, participant_id: str = PID,
                       site: Site = Depends(get_site)) -> FileResponse:
    def find(session) -> str:  # noqa: ANN001
        study = site.study(session, slug)
        for public_id, pk in session.execute(select(Participant.public_id, Participant.id)
                                             .where(Participant.study_id == study.id)):
            if pseudonym(site.secret, public_id) == participant_id:
                trial = session.scalar(select(Trial).where(Trial.participant_id == pk,
                                                           Trial.position == trial_index - 1))
                if trial is None or trial_mode(study, trial.stimulus) != "probe":
                    break
                return trial.token
        raise NotFound(f"No probe trial {trial_index} of participant {participant_id} in study "
                       f"{slug!r}; the addresses are in trials.csv's probe_record column.")
    token = await site.read(find)
    path = record_path(site.settings.data_dir, slug, token)
    if not path.is_file():
        raise NotFound("This trial has no record (its probe never ran).")
    return FileResponse(path, media_type="application/octet-stream",
                        filename=f"{slug}-{participant_id}-{trial_index}.npz")
