"""No cheating: before a trial is answered, nothing the browser can fetch tells which agent leads.

A scripted participant records every response of a whole session (pages, script, style, JSON,
posters, question videos in full and by range, reloads, headers) and, before each answer, the
transcript is searched for that trial's secrets in every form the server would use: a "leader"
field or text with the label, the review video's token (the file's own name, which no URL ever
carries: each participant knows every file by an alias of their own), its bytes (whole or any
served range), the manifest id and episode seed of the stimulus. Review videos cannot be fetched by
guessing, answers cannot be changed after the feedback, and an answer that came sooner than the
video could be seen is flagged ``too_fast`` in the export.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import re
from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import select

from app.errors import Msg
from app.storage.models import Answer, Stimulus, Trial
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person, media_file
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env, build_env

# Any "leader…" word followed closely by a number, in HTML, script or CSS.
LEADER_NUMBER = re.compile(r"leader\w*\W{0,6}\d", re.IGNORECASE)
LEADER_WORD = re.compile(r"leader(?!id_)", re.IGNORECASE)  # not the cookie names leaderid_*


@pytest.fixture(scope="module")
def distinct_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every stimulus with videos of its own (so a review's bytes identify that stimulus)."""
    root = tmp_path_factory.mktemp("distinct") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=2, seconds=2.0,
                            share_media=False, seed=7)
    return root


@pytest.fixture
def leak_env(tmp_path: Path, sqlite_url: str, distinct_set: Path):  # noqa: ANN201
    built = build_env(tmp_path, sqlite_url, distinct_set)
    with built.client:
        yield built
    built.db.dispose()


class Recorder:
    """Every response the participant's browser received, with its request."""

    def __init__(self, person: Person) -> None:
        self.responses: list[tuple[str, str, int, dict[str, str], bytes]] = []
        person.client.event_hooks["response"] = [self._record]

    def _record(self, response) -> None:  # noqa: ANN001
        response.read()
        self.responses.append((response.request.method, str(response.request.url),
                               response.status_code, dict(response.headers), response.content))

    def mark(self) -> int:
        return len(self.responses)


def secrets_of(env: Env, token: str) -> dict:
    with env.db.read() as s:
        stimulus = s.scalar(select(Stimulus).join(Trial, Trial.stimulus_id == Stimulus.id)
                            .where(Trial.token == token))
    media = env.study.media_dir
    review = {fmt: (media / f"{stimulus.review_token}.{fmt}").read_bytes() for fmt in stimulus.formats}
    return {"leader": stimulus.leader_label, "review_token": stimulus.review_token,
            "review_bytes": review, "key": stimulus.stimulus_key, "seed": stimulus.seed,
            "question_token": stimulus.question_token}


def _json_leaders(value: object, path: str = "") -> list[str]:
    found = []
    if isinstance(value, dict):
        for k, v in value.items():
            if "leader" in str(k).lower():
                found.append(f"{path}.{k}={v!r}")
            found += _json_leaders(v, f"{path}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            found += _json_leaders(v, f"{path}[{i}]")
    return found


def leaks(recorder: Recorder, secret: dict, answered_urls: set[str], media: Path) -> list[str]:
    """Every trace of ``secret`` in the recorded responses (answers to other trials may name
    their own leader: those are ``answered_urls``)."""
    found = []
    review_hashes = {hashlib.sha256(b).hexdigest() for b in secret["review_bytes"].values()}
    texts = [secret["review_token"], secret["question_token"], secret["key"]]
    seed_pattern = re.compile(rf"\b{secret['seed']}\b")
    for method, url, status, headers, body in recorder.responses:
        where = f"{method} {url} ({status})"
        head = json.dumps(headers)
        kind = headers.get("content-type", "")
        if any(t in url or t in head for t in texts) or LEADER_WORD.search(head):
            found.append(f"{where}: file token, stimulus id or leader in the URL or headers")
        if hashlib.sha256(body).hexdigest() in review_hashes:
            found.append(f"{where}: the review video's bytes")
        if kind.startswith(("video/", "image/")):
            # Every media byte served is a slice of the file its URL's alias stands for (the
            # other pictures are the site's icon and the instructions' practice frame).
            if "/media/" in url:
                name = media_file(url)
                if method == "GET" and body not in (media / name).read_bytes():
                    found.append(f"{where}: bytes that are not those of {name}")
            continue
        text = body.decode("utf-8", "replace")
        if any(t in text for t in texts) or seed_pattern.search(text):
            found.append(f"{where}: file token, stimulus id or episode seed in the body")
        if kind.startswith("application/json"):
            named = _json_leaders(json.loads(text or "null"))
            if named and url not in answered_urls:
                found.append(f"{where}: JSON names a leader {named}")
        elif LEADER_NUMBER.search(text):
            found.append(f"{where}: 'leader' next to a number: {LEADER_NUMBER.search(text)[0]!r}")
    return found


def recorded_task(person: Person) -> Recorder:
    """A participant brought to the task page as a browser is (entry, consent, check, the page and
    its assets), every response recorded from the first."""
    recorder = Recorder(person)
    person.enter_mturk()
    person.consent()
    person.pass_check()
    task = person.follow("/task")
    person.page_csrf("/task")
    for asset in re.findall(r'(?:src|href)="(/static/[^"]+)"', task.text):
        assert person.client.get(asset).status_code == 200
    return recorder


def test_nothing_fetched_before_an_answer_reveals_its_leader(leak_env: Env) -> None:
    env = leak_env
    person = Person(env.client.app)
    recorder = recorded_task(person)
    answered_urls: set[str] = set()
    seen_tokens = []
    while True:
        state = person.trial().json()
        trial = state["trial"]
        if trial is None:
            break
        token = trial["token"]
        seen_tokens.append(token)
        # Everything a browser does with a trial before answering it: poster, both videos in
        # full and by range (seeking), a reload of the page and of the trial, the state.
        assert person.client.get(trial["poster"]).status_code == 200
        for url in trial["video"].values():
            assert person.client.get(url).status_code == 200
            assert person.client.get(url, headers={"Range": "bytes=100-300"}).status_code == 206
            assert person.client.head(url).status_code == 200
        person.follow("/task")
        assert person.trial().json()["trial"]["token"] == token
        person.client.get(person.base + "/api/state")
        assert person.stop(token).status_code == 200
        secret = secrets_of(env, token)
        assert secret["question_token"] != secret["review_token"]
        found = leaks(recorder, secret, answered_urls, env.study.media_dir)
        assert found == [], found
        answer_url = f"http://testserver{person.base}/api/trials/{token}/answer"
        response = person.answer(token, secret["leader"])
        assert response.status_code == 200
        assert response.json()["leader"] == secret["leader"]  # the feedback, after storing
        answered_urls.add(answer_url)
        review = response.json()["review"]["webm"]
        assert media_file(review) == f"{secret['review_token']}.webm"
        assert person.client.get(review).status_code == 200
    assert len(seen_tokens) == env.study.total_trials
    assert len(recorder.responses) > 10 * env.study.total_trials
    # The search does find the leader once it was sent: the last answer's feedback and the review
    # video it then fetched. A file's own token never appears, not even after the answer.
    found = leaks(recorder, secret, set(), env.study.media_dir)
    assert any("JSON names a leader" in f for f in found)
    assert any("review video's bytes" in f for f in found)
    assert not any("file token" in f for f in found), found


def test_review_video_cannot_be_fetched_by_guessing(leak_env: Env) -> None:
    env = leak_env
    person = Person(env.client.app)
    person.begin()
    trial = person.trial().json()["trial"]
    secret = secrets_of(env, trial["token"])
    question = trial["video"]["webm"]
    # Even knowing both files' tokens, the review's alias made from the question's is refused:
    # the signature covers the alias.
    alias = question.split("?")[0].rsplit("/", 1)[1].split(".")[0]
    flip = int(secret["question_token"], 16) ^ int(secret["review_token"], 16)
    guessed_alias = alias[:16] + format(int(alias[16:], 16) ^ flip, "016x")
    guessed = question.replace(alias, guessed_alias)
    assert guessed != question and media_file(guessed) == f"{secret['review_token']}.webm"
    refused = person.client.get(guessed)
    assert refused.status_code == 403 and refused.json()["detail"] == Msg.MEDIA_FORBIDDEN
    bare = person.client.get(f"{person.base}/media/{secret['review_token']}.webm")
    assert bare.status_code == 404  # a file's own name is no media address at all
    stranger = Person(env.client.app)
    stranger.begin()
    assert stranger.client.get(question).status_code == 403  # a URL works in its own session only
    for path in ("/media/../manifest.json", "/media/%2e%2e%2fmanifest.json", "/media/manifest.json",
                 "/../data/leaderid.sqlite3", "/media/..%2f..%2fmanifest.json"):
        response = person.client.get(person.base + path)
        assert response.status_code in (403, 404), (path, response.status_code)
        assert b"leader_label" not in response.content and b"stimuli" not in response.content
    for path in ("/static/../app/settings.py", "/static/%2e%2e/pyproject.toml", "/manifest.json"):
        assert person.client.get(path).status_code == 404


def _db_answers(env: Env) -> list[tuple]:
    with env.db.read() as s:
        return [(a.trial_id, a.choice_label, a.confidence, a.score, a.idempotency_key,
                 a.received_at) for a in s.scalars(select(Answer).order_by(Answer.id))]


def test_answers_cannot_be_changed_after_the_feedback(leak_env: Env) -> None:
    env = leak_env
    person = Person(env.client.app)
    person.begin()
    token = person.trial().json()["trial"]["token"]
    leader = secrets_of(env, token)["leader"]
    wrong = next(n for n in range(1, 7) if n != leader)
    first = person.answer(token, wrong, confidence=90, key="first-key-0001")
    assert first.status_code == 200 and first.json()["correct"] is False
    before = _db_answers(env)
    # Knowing the leader now, try to take the answer back: another key, the same key with another
    # choice, a late space press, the next trial's token with this one's body.
    other = person.answer(token, leader, key="second-key-002")
    assert other.status_code == 409 and other.json()["detail"] == Msg.ALREADY_ANSWERED
    same_key = person.answer(token, leader, confidence=10, key="first-key-0001")
    assert same_key.status_code == 200 and same_key.json()["replayed"] is True
    assert same_key.json()["choice"] == wrong and same_key.json()["correct"] is False
    assert person.stop(token).status_code == 409
    assert _db_answers(env) == before


def test_answer_sooner_than_the_video_is_flagged_in_the_export(leak_env: Env) -> None:
    env = leak_env
    site = env.client.app.state.site
    person = Person(env.client.app)
    person.begin()
    # 1: answered at once, "the video ended" (it lasts 2 s): impossible to have watched it.
    fast = person.trial().json()["trial"]["token"]
    assert person.answer(fast, 1, video_time=None).status_code == 200
    # 2: stopped at 1.2 s and answered 3 s after the video was issued: plausible.
    slow = person.trial().json()["trial"]["token"]
    with env.db.read() as s:
        issued = s.scalar(select(Trial.issued_at).where(Trial.token == slow))
    site.now = lambda: issued + timedelta(seconds=1.3)
    assert person.stop(slow, video_time=1.2).status_code == 200
    site.now = lambda: issued + timedelta(seconds=3)
    assert person.answer(slow, 1, video_time=1.2).status_code == 200
    del site.now
    researcher = type(person.client)(env.client.app)
    assert sign_in(researcher, "test-researcher-token").status_code == 303
    export = researcher.get(f"/researcher/studies/{env.study.slug}/export/trials.csv")
    assert export.status_code == 200
    rows = {int(r["trial_index"]): r for r in csv.DictReader(io.StringIO(export.text))}
    assert rows[1]["too_fast"] == "1" and rows[2]["too_fast"] == "0"  # trial_index is 1-based
    dictionary = researcher.get(f"/researcher/studies/{env.study.slug}/export/data-dictionary.csv")
    assert "too_fast" in dictionary.text
