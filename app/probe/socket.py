"""The probe trial's WebSocket and its review replay.

``/study/{slug}/api/trials/{token}/probe``: the participant's session cookie, a same-origin page,
an issued, unanswered probe trial of theirs. The server sends ``start`` (the trial's numbers, the
robots and the probe at the current step), then a ``frame`` every step and ``ended`` at the
trial's length; the page sends ``{"t": "target", "x": .., "y": ..}`` (world units; clamped to the
arena) and ``{"t": "stop", "client_ms": ..}``, answered by ``stopped`` with the points a right
answer scores (the server's clock, as in a watch trial). Nothing sent names the leader or the goal.

Bad input closes the socket with a code that says why (the loop and other trials go on):
4400 a message that is not the JSON above, 1009 one over ``MAX_MESSAGE`` bytes, 4429 far more
targets than ``TARGET_RATE`` a second (a few too many are just dropped), 4401 no session, 4403
another site's page, 4404 not this participant's trial, 4409 not a probe trial, already answered
or opened in another window.

``GET /study/{slug}/api/trials/{token}/replay``: after the answer, the whole trial with the
leader's number and the goal, for the review.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from urllib.parse import urlparse

from fastapi import APIRouter, Path, Request, WebSocket
from sqlalchemy import select
from sqlalchemy.orm import joinedload
from starlette.websockets import WebSocketDisconnect

from app.errors import Conflict, Msg, NotFound, ServiceError, Unauthenticated
from app.participant import journey as P
from app.participant import trials as T
from app.probe.look import review_look
from app.probe.loop import DT, Connection, ProbeLoop
from app.probe.storage import load_record, record_path
from app.storage.models import Trial
from app.web.site import COOKIE_NAME, Site

__all__ = ["MAX_MESSAGE", "TARGET_RATE", "router"]

router = APIRouter(prefix="/study/{slug}/api/trials/{trial_token}")
MAX_MESSAGE = 256
TARGET_RATE = 40.0   # targets a second a page may send (it sends 20); the excess is dropped
FLOOD = 200          # dropped in one second: the socket is closed
NOT_PROBE = "This trial is not a probe trial; reload the page."
TOKEN_PATH = Path(min_length=1, max_length=64)


@dataclass(frozen=True)
class Opened:
    algorithm: str
    n_agents: int
    seed: int
    seconds: float
    labels: list[int]
    leader: int


def _codes(exc: ServiceError) -> int:
    if isinstance(exc, Unauthenticated):
        return 4401
    if isinstance(exc, NotFound):
        return 4404
    return 4409


def _owned(session, participant, token: str) -> Trial:  # noqa: ANN001
    trial = session.scalar(select(Trial).where(Trial.token == token, Trial.participant_id == participant.id)
                           .options(joinedload(Trial.stimulus), joinedload(Trial.answer)))
    if trial is None:
        raise NotFound(Msg.UNKNOWN_TRIAL)
    return trial


def _open(site: Site, slug: str, cookie: str | None, token: str):  # noqa: ANN202
    def run(session) -> Opened:  # noqa: ANN001
        study = site.study(session, slug)
        participant = P.authenticate(session, study, cookie, site.now())
        trial = _owned(session, participant, token)
        if T.trial_mode(study, trial.stimulus) != "probe":
            raise Conflict(NOT_PROBE)
        if trial.answer is not None:
            raise Conflict(Msg.ALREADY_ANSWERED)
        if trial.issued_at is None:
            raise Conflict(Msg.NOT_ISSUED)
        spec = study.spec(trial.stimulus.condition_id)
        stimulus = trial.stimulus
        return Opened(spec.algorithm, stimulus.n_agents, int(stimulus.seed or 0),
                      study.seconds_for(stimulus.condition_id), list(stimulus.labels),
                      stimulus.leader_label)
    return run


def _record_stop(site: Site, slug: str, cookie: str | None, token: str, video_time: float,
                 client_ms: float | None):  # noqa: ANN202
    def run(session) -> dict:  # noqa: ANN001
        study = site.study(session, slug)
        participant = P.authenticate(session, study, cookie, site.now())
        trial = T.record_stop(session, study, participant, token, video_time, client_ms, site.now(),
                              probe=True)
        scored = T.stop_score(study, trial)
        return {"points_if_right": scored.score, "clamped": scored.clamped}
    return run


def _same_origin(websocket: WebSocket) -> bool:
    origin = websocket.headers.get("origin")
    return origin is None or urlparse(origin).netloc == websocket.headers.get("host")


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


@router.websocket("/probe")
async def probe_socket(websocket: WebSocket, slug: str, trial_token: str) -> None:
    site: Site = websocket.app.state.site
    loop: ProbeLoop = websocket.app.state.probe
    await websocket.accept()
    if not _same_origin(websocket):
        await websocket.close(4403, "the probe opens only from the study's own pages")
        return
    cookie = websocket.cookies.get(COOKIE_NAME)
    if not cookie:
        await websocket.close(4401, Msg.NO_SESSION[:120])
        return
    try:
        opened = await site.write(_open(site, slug, cookie, trial_token))
        run = loop.open_run(slug, trial_token, opened.algorithm, opened.n_agents, opened.seed,
                            opened.seconds, opened.labels, opened.leader)
    except ServiceError as exc:
        await websocket.close(_codes(exc), str(exc)[:120])
        return
    conn = Connection(websocket, loop.late)
    await loop.attach(trial_token, conn)
    conn.push(loop.message(run, "start", steps=run.steps, dt=DT, labels=run.labels,
                           state=run.state, target=[float(v) for v in run.target]), 0.0, keep=True)
    loop.resume(run, site.now())
    tokens, refill, dropped, window = TARGET_RATE, time.monotonic(), 0, time.monotonic()
    code, reason = 1000, ""
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            text = message.get("text")
            if text is None:
                code, reason = 4400, "send JSON text messages"
                break
            if len(text) > MAX_MESSAGE:
                code, reason = 1009, f"a message is at most {MAX_MESSAGE} bytes"
                break
            try:
                body = json.loads(text)
            except ValueError:
                code, reason = 4400, "a message is one JSON object"
                break
            kind = body.get("t") if isinstance(body, dict) else None
            if kind == "target":
                x, y = _number(body.get("x")), _number(body.get("y"))
                if x is None or y is None:
                    code, reason = 4400, "a target is {\"t\": \"target\", \"x\": number, \"y\": number}"
                    break
                now = time.monotonic()
                tokens = min(TARGET_RATE, tokens + (now - refill) * TARGET_RATE)
                refill = now
                if now - window > 1.0:
                    window, dropped = now, 0
                if tokens < 1.0:
                    dropped += 1
                    if dropped > FLOOD:
                        code, reason = 4429, f"too many messages: send at most {TARGET_RATE:g} targets a second"
                        break
                    continue
                tokens -= 1.0
                if not run.done:
                    reach = 1.0 - 0.05
                    run.target[:] = (max(-reach, min(reach, x)), max(-reach, min(reach, y)))
            elif kind == "stop":
                client_ms = _number(body.get("client_ms"))
                loop.stop(run)
                step = run.stopped_step if run.stopped_step is not None else run.step
                try:
                    scored = await site.write(_record_stop(site, slug, cookie, trial_token, step * DT,
                                                           client_ms if client_ms and client_ms >= 0 else None))
                except ServiceError as exc:
                    code, reason = _codes(exc), str(exc)[:120]
                    break
                conn.push(loop.message(run, "stopped", **scored), 0.0, keep=True)
            else:
                code, reason = 4400, "unknown message: send {\"t\": \"target\", ...} or {\"t\": \"stop\"}"
                break
    except WebSocketDisconnect:
        pass
    finally:
        loop.detach(trial_token, conn, site.now())
        await conn.close(code, reason)


@router.get("/replay")
async def replay(slug: str, request: Request, trial_token: str = TOKEN_PATH) -> dict:
    """The answered trial again, the leader's number and the goal with it (the review)."""
    site: Site = request.app.state.site
    cookie = request.cookies.get(COOKIE_NAME)
    if not cookie:
        raise Unauthenticated(Msg.NO_SESSION)

    def read(session) -> dict:  # noqa: ANN001
        study = site.study(session, slug)
        participant = P.authenticate(session, study, cookie)
        trial = _owned(session, participant, trial_token)
        if T.trial_mode(study, trial.stimulus) != "probe":
            raise Conflict(NOT_PROBE)
        if trial.answer is None:
            raise Conflict("The review opens once the answer is stored.")
        return {"size": study.definition.video.size}
    size = (await site.read(read))["size"]
    record = load_record(record_path(site.settings.data_dir, slug, trial_token))
    if record is None:
        raise NotFound("This trial's record is missing.")
    return {"dt": DT, "look": review_look(size), "labels": record["labels"].tolist(), "leader": record["leader_label"],
            "goal": [round(float(v), 4) for v in record["goal"]],
            "robots": record["positions"].round(4).tolist(), "probe": record["probe"].round(4).tolist(),
            "targets": record["targets"].round(4).tolist()}
