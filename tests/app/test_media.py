"""Stimulus files: range requests, cache headers, and who may fetch which file."""

from __future__ import annotations

import re

from sqlalchemy import select

from app.errors import Msg
from app.storage.models import Participant, Stimulus
from tests.app.flow import Person, media_file
from tests.app.study_env import Env


def test_question_video_supports_range_requests_and_caching(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    person.begin()
    url = person.trial().json()["trial"]["video"]["webm"]
    full = person.client.get(url)
    assert full.status_code == 200 and full.headers["content-type"] == "video/webm"
    assert full.headers["accept-ranges"] == "bytes"
    assert full.headers["cache-control"] == "private, max-age=21600, immutable"
    # The participant's own ETag, and no Last-Modified: file times would tell catch videos
    # (rendered last) from the scored ones.
    assert full.headers.get("etag") and "last-modified" not in full.headers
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
    question = media_file(trial["video"]["webm"])
    with sqlite_env.db.read() as s:
        stimulus = s.scalar(select(Stimulus).where(Stimulus.question_token == question[:16]))
    # Before the answer the page has no review URL; one made up from the stored token is refused,
    # signed or not, and so is the file's own name (files are only served under an alias).
    unsigned = f"{person.base}/media/{stimulus.review_token}.webm"
    assert person.client.get(unsigned).status_code == 404
    query = trial["video"]["webm"].split("?", 1)[1]
    assert person.client.get(f"{unsigned}?{query}").status_code == 404
    made_up = f"{person.base}/media/{'0' * 16}{stimulus.review_token}.webm"
    locked = person.client.get(made_up)
    assert locked.status_code == 403 and locked.json()["detail"] == Msg.MEDIA_FORBIDDEN
    assert person.client.get(made_up + "?e=99999999999&s=" + "0" * 32).status_code == 403
    answer = person.answer(trial["token"], 1).json()
    review_url = answer["review"]["webm"]
    assert media_file(review_url) == f"{stimulus.review_token}.webm"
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
    alias = url.split("?")[0].rsplit("/", 1)[1].split(".")[0]
    # Another file under this URL's signature: refused (the signature covers the alias).
    other_alias = alias[:16] + foreign.question_token
    assert person.client.get(f"{person.base}/media/{other_alias}.webm?{query}").status_code == 403
    assert person.client.get(trial["poster"]).headers["content-type"] == "image/png"
    for name in ("..%2F..%2Fmanifest.json", "manifest.json", "ABCDEF0123456789.webm",
                 f"{foreign.question_token}.webm", "0" * 31 + "G.webm"):
        response = person.client.get(f"{person.base}/media/{name}?{query}")
        assert response.status_code == 404 and response.json()["detail"]


def test_each_participant_knows_a_file_by_a_name_of_their_own(sqlite_env: Env) -> None:
    """Finding 3 of issue 19: video and poster names were the same for everyone in a condition,
    so a list of names with their leaders passed between participants. Now two participants who
    see the same video get different URLs for it, neither URL names the file, and the server
    still serves each the same bytes."""
    app = sqlite_env.client.app
    people = [Person(app) for _ in range(3)]
    for person in people:
        person.begin()
    with sqlite_env.db.read() as s:
        condition = {p.public_id: p.condition_id for p in s.scalars(select(Participant))}
        tokens = {t for row in s.execute(select(Stimulus.question_token, Stimulus.review_token,
                                                Stimulus.poster_token)) for t in row}
    first, _, third = people
    mine = [re.search(r'"public_id": "(\w+)"', p.follow("/task").text).group(1) for p in people]
    assert condition[mine[0]] == condition[mine[2]] != condition[mine[1]]  # balanced: 1 and 3 share
    seen: dict[str, dict[str, tuple]] = {}
    for who, person in (("first", first), ("third", third)):
        while (state := person.trial().json())["trial"] is not None:
            trial = state["trial"]
            urls = {"webm": trial["video"]["webm"], "mp4": trial["video"]["mp4"],
                    "poster": trial["poster"]}
            answer = person.answer(trial["token"], trial["labels"][0]).json()
            urls["review"] = answer["review"]["webm"]
            for url in urls.values():
                assert not any(t in url for t in tokens), url  # no URL names a file
            key = media_file(urls["webm"])  # which video this is (only the server can tell)
            bodies = {k: person.client.get(u).content for k, u in urls.items()}
            seen.setdefault(key, {})[who] = (urls, bodies)
    shared = [v for v in seen.values() if len(v) == 2]
    assert len(shared) == sqlite_env.study.total_trials  # they saw the same videos...
    for pair in shared:
        (urls_a, bodies_a), (urls_b, bodies_b) = pair.values()
        for kind in urls_a:
            assert urls_a[kind].split("?")[0] != urls_b[kind].split("?")[0]  # ...by other names
            assert bodies_a[kind] == bodies_b[kind]
            # Nor do the headers name it: each participant's ETag is their own.
            etags = [person.client.head(u).headers["etag"] for person, u in
                     ((first, urls_a[kind]), (third, urls_b[kind]))]
            assert etags[0] != etags[1] and all(len(e) == 34 for e in etags)
            # And one participant's name of a file does not open it for the other.
            assert third.client.get(urls_a[kind]).status_code == 403


def test_pages_send_security_headers(sqlite_env: Env) -> None:
    person = Person(sqlite_env.client.app)
    response = person.get()
    assert "frame-ancestors 'self' https://*.mturk.com" in response.headers["content-security-policy"]
    assert response.headers["cache-control"] == "no-store"
    assert response.headers["x-content-type-options"] == "nosniff"
