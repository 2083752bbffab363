"""Stimulus files: range requests, cache headers, and who may fetch which file."""

from __future__ import annotations

from sqlalchemy import select

from app.models import Participant, Stimulus
from app.services.errors import Msg
from tests.app.conftest import Env
from tests.app.flow import Person


def test_question_video_supports_range_requests_and_caching(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    url = person.trial().json()["trial"]["video"]["webm"]
    full = person.client.get(url)
    assert full.status_code == 200 and full.headers["content-type"] == "video/webm"
    assert full.headers["accept-ranges"] == "bytes"
    assert full.headers["cache-control"] == "private, max-age=21600, immutable"
    assert full.headers.get("etag") and full.headers.get("last-modified")
    part = person.client.get(url, headers={"Range": "bytes=10-99"})
    assert part.status_code == 206
    assert part.headers["content-range"] == f"bytes 10-99/{len(full.content)}"
    assert part.content == full.content[10:100]
    tail = person.client.get(url, headers={"Range": "bytes=-16"})
    assert tail.status_code == 206 and tail.content == full.content[-16:]
    head = person.client.head(url)
    assert head.status_code == 200 and head.content == b""
    assert int(head.headers["content-length"]) == len(full.content)
    bad = person.client.get(url, headers={"Range": f"bytes={len(full.content) + 10}-"})
    assert bad.status_code == 416


def test_review_video_only_after_answering(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    trial = person.trial().json()["trial"]
    question = trial["video"]["webm"].split("?")[0].rsplit("/", 1)[1]
    with sqlite_env.db.read() as s:
        stimulus = s.scalar(select(Stimulus).where(Stimulus.question_token == question[:16]))
    # Before the answer the page has no review URL; one made up from the stored token is refused.
    unsigned = f"{person.base}/media/{stimulus.review_token}.webm"
    locked = person.client.get(unsigned)
    assert locked.status_code == 403 and locked.json()["detail"] == Msg.MEDIA_FORBIDDEN
    forged = person.client.get(unsigned + "?e=99999999999&s=" + "0" * 32)
    assert forged.status_code == 403
    answer = person.answer(trial["token"], 1).json()
    review_url = answer["review"]["webm"]
    assert review_url.startswith(unsigned + "?")
    assert person.client.get(review_url).status_code == 200
    assert person.client.get(review_url, headers={"Range": "bytes=0-9"}).status_code == 206
    # Another participant (another cookie) cannot use that URL, nor can a browser with no session.
    other = Person(sqlite_env.client.app)
    other.begin()
    assert other.client.get(review_url).status_code == 403
    assert other.client.get(trial["video"]["webm"]).status_code == 403
    assert Person(sqlite_env.client.app).client.get(review_url).status_code == 401


def test_signature_covers_the_file_name(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    trial = person.trial().json()["trial"]
    url = trial["video"]["webm"]
    assert person.client.get(url.replace(".webm?", ".mp4?")).status_code == 403
    with sqlite_env.db.read() as s:
        mine = s.scalars(select(Participant)).one().condition_id
        foreign = s.scalars(select(Stimulus).where(Stimulus.condition_id != mine)).first()
    query = url.split("?", 1)[1]
    assert person.client.get(f"{person.base}/media/{foreign.question_token}.webm?{query}").status_code == 403
    assert person.client.get(trial["poster"]).headers["content-type"] == "image/png"
    for name in ("..%2F..%2Fmanifest.json", "manifest.json", "ABCDEF0123456789.webm"):
        response = person.client.get(f"{person.base}/media/{name}?{query}")
        assert response.status_code == 404 and response.json()["detail"]


def test_pages_send_security_headers(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    response = person.get()
    assert "frame-ancestors 'self' https://*.mturk.com" in response.headers["content-security-policy"]
    assert response.headers["cache-control"] == "no-store"
    assert response.headers["x-content-type-options"] == "nosniff"
