"""Catch trials and clutter end to end in real Chromium (Playwright): a participant goes through a
study with 2 catch trials and ``clutter = "high"``, over a stimulus set really rendered by
``training.render.stimuli`` (distractors in the videos, catch episodes of the leader-only team), fails one
catch trial, and the exports show the catch results and the exclusion."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from app.storage.models import Participant, ParticipantStatus
from tests.app.chromium import enter_direct, finish, shown_trial
from tests.app.live_server import serving
from tests.app.researcher_client import export_csvs, sign_in
from tests.app.study_env import Env, env_for_file, write_study_file

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def real_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from training.render.stimuli import build_stimulus_set

    root = tmp_path_factory.mktemp("catch-browser") / "set"
    build_stimulus_set(root, ["scripted_pd", "random"], demos=1, trials=2, n_agents=6, seed=11,
                       size=96, seconds=1.0, fps=10, formats=("mp4",), workers=1, progress=False,
                       clutter="high", catch=2)
    return root


@pytest.fixture
def live(tmp_path: Path, sqlite_url: str, real_set: Path) -> Iterator[tuple[Env, str]]:
    path = write_study_file(tmp_path / "study.toml", real_set, trials="2", catch_trials="2",
                            conditions='["scripted_pd", "random"]', extra=(
                                '\n[video]\nseconds = 1.0\nfps = 10\nsize = 96\nclutter = "high"\n'))
    with serving(env_for_file(tmp_path, sqlite_url, path, real_set)) as served:
        yield served


def test_a_participant_meets_catch_trials_in_a_cluttered_study(live, watched) -> None:  # noqa: ANN001
    env, base = live
    page = watched.page
    enter_direct(page, base)
    labels, roles, fails = [], [], 0
    for _ in range(1 + 2 + 2):
        page.wait_for_selector("#stop:not([disabled])")
        labels.append(page.locator("#trial-label").text_content())
        leader, role, _ = shown_trial(env)
        roles.append(role)
        page.wait_for_timeout(300)
        page.keyboard.press("Space")
        page.wait_for_selector("#choices button")
        choice = leader
        if role == "catch" and fails == 0:  # miss the first catch trial
            choice, fails = (1 if leader != 1 else 2), 1
        page.click(f"#choices button[data-label='{choice}']")
        page.click("#submit")
        page.wait_for_selector("#feedback:not(.hidden)")
        right = "Right!" in page.locator("#feedback-text").inner_text()
        assert right is (choice == leader)
        page.click("#next")
    finish(page)
    assert watched.problems == []
    assert sorted(roles) == ["catch", "catch", "demo", "trial", "trial"]
    # The page counts catch trials as ordinary videos: 4 scored videos, numbered 1..4.
    assert [label.split("Video ")[-1] for label in labels[1:]] == ["1 of 4", "2 of 4", "3 of 4", "4 of 4"]
    with env.db.read() as s:
        assert s.scalars(select(Participant)).one().status == ParticipantStatus.COMPLETED

    assert sign_in(env.client, "test-researcher-token").status_code == 303
    files = export_csvs(env.client, "trials.csv", "participants.csv", "summary.csv", "catch.csv",
                        "human-vs-ai.csv")
    phases = [t["phase"] for t in files["trials.csv"]]
    assert sorted(phases) == ["catch", "catch", "demo", "scored", "scored"]
    (person,) = files["participants.csv"]
    assert (person["catch_answers"], person["catch_failed"], person["excluded"]) == ("2", "1", "1")
    assert person["exclusion_reason"] == "failed 1 of 2 catch trials (exclude_if_catch_failed = 1)"
    assert person["scored_answers"] == "2" and person["accuracy"] == "1.0"
    catch = {(r["sample"], r["condition"]): r for r in files["catch.csv"]}
    assert (catch[("completed", "all")]["catch_answers"], catch[("completed", "all")]["catch_correct"]) == ("2", "1")
    summary = {(r["sample"], r["exclusions"], r["condition"]): r for r in files["summary.csv"]}
    condition = person["condition"]
    assert summary[("completed", "none", condition)]["participants"] == "1"
    assert summary[("completed", "catch", condition)]["participants"] == "0"
    # The AI comparison re-rolls the catch episodes with the leader-only team, not the condition's.
    ai = {t["stimulus_id"]: t["phase"] for t in files["human-vs-ai.csv"]}
    assert sorted(ai.values()) == ["catch", "catch", "demo", "scored", "scored"]
