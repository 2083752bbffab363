"""The study monitor: its figures equal those computed from the downloaded export."""

from __future__ import annotations

import csv
import io
import re
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.researcher.stats import t_interval, wilson
from tests.app.research_env import roomy, simulate
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env

ROW = re.compile(r'<tr data-condition="([^"]*)">(.*?)</tr>', re.S)
CELL = re.compile(r'data-(?:status|measure|n|fill)="([^"]+)">(.*?)</td>', re.S)
TAGS = re.compile(r"<[^>]+>")


@pytest.fixture
def roomy_env(tmp_path: Path, db_url: str, fake_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, db_url, fake_set) as built:
        yield built


def table(page: str, table_id: str) -> dict[str, dict[str, str]]:
    body = page.split(f'id="{table_id}"', 1)[1].split("</table>", 1)[0]
    return {cond: {k: " ".join(TAGS.sub(" ", v).split()) for k, v in CELL.findall(cells)}
            for cond, cells in ROW.findall(body)}


def download(client: TestClient, name: str) -> list[dict[str, str]]:
    response = client.get(f"/researcher/studies/test-study/export/{name}")
    assert response.status_code == 200
    return list(csv.DictReader(io.StringIO(response.text)))


def fmt(estimate, scale: float = 1.0) -> str:  # noqa: ANN001
    def one(v: float | None) -> str:
        return "–" if v is None else f"{v * scale:.1f}"
    if estimate.value is None:
        return "–"
    return f"{one(estimate.value)} [{one(estimate.low)}, {one(estimate.high)}]"


def test_monitor_equals_export(roomy_env: Env) -> None:
    simulate(roomy_env, seed=11)
    client = TestClient(roomy_env.client.app, raise_server_exceptions=False)
    sign_in(client, "test-researcher-token")
    home = client.get("/researcher").text
    assert 'href="/researcher/studies/test-study"' in home
    page = client.get("/researcher/studies/test-study").text
    trials = download(client, "trials.csv")
    people = download(client, "participants.csv")
    status_of = {p["participant_id"]: p["status"] for p in people}

    # Participants by status, per condition, as participants.csv has them.
    shown = table(page, "status-table")
    for condition in ("scripted_pd", "naive"):
        counts = Counter(p["status"] for p in people if p["condition"] == condition)
        for status in ("started", "in_progress", "abandoned", "completed", "withdrawn"):
            assert int(shown[condition][status]) == counts[status], (condition, status)
    assert int(shown[""]["started"]) == sum(p["status"] == "started" for p in people) == 1
    assert sum(int(shown[c]["completed"]) for c in ("scripted_pd", "naive")) == 6

    # Live and completed figures, recomputed here from trials.csv alone.
    for sample in ("all", "completed"):
        figures = table(page, f"figures-{sample}")
        for condition in ("scripted_pd", "naive"):
            rows = [t for t in trials if t["condition"] == condition and t["phase"] == "scored"
                    and (sample == "all" or status_of[t["participant_id"]] == "completed")]
            got = figures[condition]
            assert int(got["answers"]) == len(rows)
            assert int(got["participants"]) == len({t["participant_id"] for t in rows})
            correct = sum(int(t["correct"]) for t in rows)
            assert got["accuracy"] == fmt(wilson(correct, len(rows)), 100)
            assert got["score"] == fmt(t_interval([float(t["score"]) for t in rows]))
            assert got["confidence"] == fmt(t_interval([float(t["confidence"]) for t in rows]))
    # The in-progress participant's answers count live, not in the completed sample.
    live = table(page, "figures-all")
    done = table(page, "figures-completed")
    assert sum(int(live[c]["answers"]) for c in live) > sum(int(done[c]["answers"]) for c in done)

    # Participant list: every participant, with progress and last activity.
    listed = re.findall(r'<tr data-participant="(\w+)">(.*?)</tr>', page, re.S)
    assert {pid for pid, _ in listed} == {p["participant_id"] for p in people}
    for pid, cells in listed:
        person = next(p for p in people if p["participant_id"] == pid)
        assert f"{person['answers']} / 3" in cells
        assert "min ago" in cells
    abandoned = next(c for pid, c in listed if status_of[pid] == "abandoned")
    assert "120 min ago" in abandoned or "119 min ago" in abandoned

    # Prolific: the completion code and URL on the study page; the study URL with its placeholders.
    assert 'id="prolific-code">PROCODE1<' in page
    assert "https://app.prolific.com/submissions/complete?cc=PROCODE1" in page
    assert "PROLIFIC_PID={{%PROLIFIC_PID%}}" in page
    for name in ("trials.csv", "participants.csv", "summary.csv", "data-dictionary.csv",
                 "human-study.png", "human-vs-ai.csv"):
        assert f'href="/researcher/studies/test-study/export/{name}"' in page
