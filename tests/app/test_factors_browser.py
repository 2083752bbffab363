"""Issue 18's target in real Chromium (Playwright): a study of two algorithms x two clutter levels
("none", "high") within subjects, with 2 catch trials, over a stimulus set really rendered per
condition by ``training.render.stimuli``. Eight participants go through it end to end in the browser
(three of them miss a catch trial, and some scored answers are wrong); then the block orders are
balanced over the eight (every condition in every block position equally often), the catch
results and the exclusions are in the exports, and the repeated-measures model's rows are there,
without and with the exclusions. Nothing the browser gets (URLs, ids, headers, the trial's
fields) tells a catch trial from a scored one."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from app.storage.models import Participant, ParticipantStatus
from app.study.definition import load_study_definition
from tests.app.chromium import (
    AUTOPLAY,
    Watched,
    enter_direct,
    finish,
    launch,
    playwright_api,
    shown_trial,
)
from tests.app.live_server import serving
from tests.app.researcher_client import export_csvs, sign_in
from tests.app.study_env import Env, env_for_file, write_study_file

pytestmark = [pytest.mark.browser, pytest.mark.slow]

PEOPLE = 8
CONDITIONS = ("scripted_pd/no-clutter", "scripted_pd/high-clutter", "random/no-clutter",
              "random/high-clutter")


def _study_file(path: Path, stimuli: Path) -> Path:
    return write_study_file(path, stimuli, per_condition=PEOPLE, design='"within"', trials=None,
                            trials_per_block="1", catch_trials="2",
                            conditions='["scripted_pd", "random"]', extra=(
                                '\n[video]\nseconds = 2.0\nfps = 10\nsize = 96\nformats = ["mp4"]\n'
                                '\n[factors]\nclutter = ["none", "high"]\n'))


@pytest.fixture(scope="module")
def factor_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Rendered once for the module: 4 conditions x (1 demo + 4 trials + 2 catch)."""
    from training.render.stimuli import build_stimulus_set

    root = tmp_path_factory.mktemp("factors-browser") / "set"
    definition = load_study_definition(_study_file(tmp_path_factory.mktemp("f") / "s.toml", root))
    specs = definition.condition_specs(definition.conditions)
    assert tuple(s.name for s in specs) == CONDITIONS
    build_stimulus_set(root, ["scripted_pd", "random"], demos=1,
                       trials=definition.pool_for(len(specs)), n_agents=6, seed=18, size=96,
                       seconds=2.0, fps=10, formats=("mp4",), workers=1, progress=False,
                       catch=2, conditions=[s.as_dict() for s in specs])
    return root


@pytest.fixture
def live(tmp_path: Path, sqlite_url: str, factor_set: Path) -> Iterator[tuple[Env, str]]:
    path = _study_file(tmp_path / "study.toml", factor_set)
    with serving(env_for_file(tmp_path, sqlite_url, path, factor_set)) as served:
        yield served


MEDIA_URL = re.compile(r"^/study/test-study/media/[0-9a-f]{32}\.mp4\?e=\d+&s=[0-9a-f]+$")


def _run_participant(env: Env, watched: Watched, base: str, index: int, seen: list[dict]) -> None:
    page = watched.page
    enter_direct(page, base)
    missed_catch = False
    for _ in range(1 + len(CONDITIONS) + 2):
        page.wait_for_selector("#stop:not([disabled])")
        leader, role, block = shown_trial(env)
        src = page.evaluate("() => document.getElementById('video').currentSrc")
        head = page.request.head(src)
        seen.append({"role": role, "path": src.split(base, 1)[1],
                     "headers": {k for k in head.headers if k not in ("date", "etag")},
                     "length": int(head.headers["content-length"]),
                     "last_modified": head.headers.get("last-modified")})
        page.wait_for_timeout(150)
        page.keyboard.press("Space")
        page.wait_for_selector("#choices button")
        choice = leader
        wrong = 1 if leader != 1 else 2
        if role == "catch" and index % 3 == 0 and not missed_catch:
            choice, missed_catch = wrong, True  # participants 0, 3 and 6 miss a catch trial
        elif role == "trial" and (index + block) % 3 == 0:
            choice = wrong  # some wrong scored answers, so the model has something to fit
        page.click(f"#choices button[data-label='{choice}']")
        page.click("#submit")
        page.wait_for_selector("#feedback:not(.hidden)")
        page.click("#next")
    finish(page)


def test_two_algorithms_by_two_clutter_levels_within_subjects_with_catch_trials(live) -> None:  # noqa: ANN001
    env, base = live
    seen: list[dict] = []
    with playwright_api().sync_playwright() as pw:
        browser = launch(pw, AUTOPLAY)
        try:
            for index in range(PEOPLE):  # a fresh context (cookies) per participant
                context = browser.new_context(viewport={"width": 1000, "height": 800})
                watched = Watched(context.new_page())
                watched.page.set_default_timeout(20_000)
                _run_participant(env, watched, base, index, seen)
                assert watched.problems == [], (index, watched.problems)
                context.close()
        finally:
            browser.close()
    with env.db.read() as s:
        people = s.scalars(select(Participant)).all()
        assert len(people) == PEOPLE
        assert all(p.status == ParticipantStatus.COMPLETED for p in people)

    # Nothing served tells a catch trial apart: the same URL shape and headers (no file times).
    catch = [v for v in seen if v["role"] == "catch"]
    scored = [v for v in seen if v["role"] == "trial"]
    assert len(catch) == 2 * PEOPLE and len(scored) == len(CONDITIONS) * PEOPLE
    assert all(MEDIA_URL.match(v["path"]) for v in seen), seen[0]["path"]
    assert {frozenset(v["headers"]) for v in seen} == {frozenset(seen[0]["headers"])}
    assert all(v["last_modified"] is None for v in seen)

    assert sign_in(env.client, "test-researcher-token").status_code == 303
    # The monitor shows the figures and the model without and with the exclusions.
    monitor = env.client.get("/researcher/studies/test-study")
    assert monitor.status_code == 200
    for marker in ('id="figures-completed"', 'id="figures-completed-excluded"', 'id="catch"',
                   'data-exclusions="none"', 'data-exclusions="catch"', CONDITIONS[3]):
        assert marker in monitor.text, marker
    files = export_csvs(env.client, "trials.csv", "participants.csv", "summary.csv", "catch.csv",
                        "repeated-measures.csv", "data-dictionary.csv")

    # Balanced block orders: the 4 rows of the Williams square twice each, so every condition
    # stands in every block position exactly twice.
    persons = files["participants.csv"]
    assert Counter(p["order_row"] for p in persons) == {str(r): 2 for r in range(4)}
    orders = [p["condition_order"].split(">") for p in persons]
    for position in range(len(CONDITIONS)):
        assert Counter(o[position] for o in orders) == {c: 2 for c in CONDITIONS}, position

    # Every answer names its condition with the condition's algorithm and clutter.
    trials = files["trials.csv"]
    for t in trials:
        assert t["condition"] in CONDITIONS
        assert t["clutter"] == ("high" if t["condition"].endswith("high-clutter") else "none")
        expected = "leader_only" if t["phase"] == "catch" else t["condition"].split("/")[0]
        assert t["algorithm"] == expected and t["seconds"] == "2.000"
    phases = Counter(t["phase"] for t in trials)
    assert phases == {"demo": PEOPLE, "scored": len(CONDITIONS) * PEOPLE, "catch": 2 * PEOPLE}

    # Catch results and exclusions.
    excluded = [p for p in persons if p["excluded"] == "1"]
    assert len(excluded) == 3
    assert {p["exclusion_reason"] for p in excluded} == {
        "failed 1 of 2 catch trials (exclude_if_catch_failed = 1)"}
    assert all(p["catch_answers"] == "2" for p in persons)
    rows = {(r["sample"], r["condition"]): r for r in files["catch.csv"]}
    everyone = rows[("completed", "all")]
    assert (everyone["participants"], everyone["catch_answers"], everyone["catch_correct"],
            everyone["excluded"]) == (str(PEOPLE), str(2 * PEOPLE), str(2 * PEOPLE - 3), "3")
    assert sum(int(rows[("completed", c)]["catch_answers"]) for c in CONDITIONS) == 2 * PEOPLE
    assert rows[("completed", CONDITIONS[1])]["clutter"] == "high"
    summary = {(r["sample"], r["exclusions"], r["condition"]): r for r in files["summary.csv"]}
    for c in CONDITIONS:
        assert summary[("completed", "none", c)]["participants"] == str(PEOPLE)
        assert summary[("completed", "catch", c)]["participants"] == str(PEOPLE - 3)
        assert summary[("completed", "none", c)]["answers"] == str(PEOPLE)  # catch apart

    # The repeated-measures model: one row per pair of conditions, without and with exclusions.
    gee = files["repeated-measures.csv"]
    pairs = len(CONDITIONS) * (len(CONDITIONS) - 1) // 2
    assert Counter(r["exclusions"] for r in gee) == {"none": pairs, "catch": pairs}
    assert all(r["model"].startswith("GEE logistic") for r in gee)
    assert {r["n_participants"] for r in gee if r["exclusions"] == "none"} == {str(PEOPLE)}
    assert {r["n_participants"] for r in gee if r["exclusions"] == "catch"} == {str(PEOPLE - 3)}
    fitted = [r for r in gee if r["exclusions"] == "none"]
    assert all(r["odds_ratio"] != "" or r["note"] for r in fitted)
    described = {(r["file"], r["column"]) for r in files["data-dictionary.csv"]}
    assert {("trials.csv", "clutter"), ("summary.csv", "algorithm"), ("catch.csv", "seconds"),
            ("repeated-measures.csv", "exclusions")} <= described

    # Sizes: a catch video (only the leader moves) may encode smaller than a scored one; the
    # record says by how much (the issue asks only that nothing but the content differs).
    ratio = (sum(v["length"] for v in catch) / len(catch)) / (sum(v["length"] for v in scored) / len(scored))
    print(f"mean catch / scored question-video size: {ratio:.2f}; first GEE row: "
          f"OR {fitted[0]['odds_ratio'] or '-'} {fitted[0]['note'][:80]}")
