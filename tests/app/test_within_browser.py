"""A within-subjects study in real Chromium (Playwright): one participant goes through the
practice and both conditions' blocks (the page says which part it is), and the export shows each
answer's condition and block and the participant's order."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from app.storage.models import Participant, ParticipantStatus
from tests.app.chromium import current_leader, enter_direct, finish
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.live_server import serving
from tests.app.researcher_client import export_csvs, sign_in
from tests.app.study_env import Env, build_env

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def two_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("within-browser") / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=2, seconds=2.0,
                            fps=10, size=96, formats=("mp4",))
    return root


@pytest.fixture
def within_live(tmp_path: Path, sqlite_url: str, two_set: Path) -> Iterator[tuple[Env, str]]:
    with serving(build_env(tmp_path, sqlite_url, two_set, design='"within"', trials=None,
                           trials_per_block="1")) as live:
        yield live


def _answer(page, env: Env, label: str) -> None:  # noqa: ANN001
    page.wait_for_function(f"() => document.getElementById('trial-label').textContent"
                           f".startsWith({label!r})")
    page.wait_for_selector("#stop:not([disabled])")
    page.wait_for_timeout(300)
    page.keyboard.press("Space")
    page.wait_for_selector("#choices button")
    page.click(f"#choices button[data-label='{current_leader(env)}']")
    page.click("#submit")
    page.wait_for_selector("#feedback:not(.hidden)")
    assert "Right!" in page.locator("#feedback-text").inner_text()
    page.click("#next")


def test_participant_goes_through_both_blocks(within_live, watched) -> None:  # noqa: ANN001
    env, base = within_live
    page = watched.page
    enter_direct(page, base)
    _answer(page, env, "Practice 1 of 1")
    _answer(page, env, "Part 1 of 2 · Video 1 of 2")
    page.reload()  # a reload between the blocks lands on the second block's video
    _answer(page, env, "Part 2 of 2 · Video 2 of 2")
    finish(page)
    assert watched.problems == []
    with env.db.read() as s:
        participant = s.scalars(select(Participant)).one()
        assert participant.status == ParticipantStatus.COMPLETED and participant.order_row == 0

    assert sign_in(env.client, "test-researcher-token").status_code == 303
    files = export_csvs(env.client, "trials.csv", "participants.csv", "repeated-measures.csv")
    (person,) = files["participants.csv"]
    assert person["condition_order"] == "scripted_pd>naive" and person["order_row"] == "0"
    rows = [(t["phase"], t["block"], t["condition"], t["correct"]) for t in files["trials.csv"]]
    assert rows == [("demo", "0", "scripted_pd", "1"), ("scored", "1", "scripted_pd", "1"),
                    ("scored", "2", "naive", "1")]
    (gee,) = files["repeated-measures.csv"]
    assert gee["comparison"] == "naive vs scripted_pd" and gee["estimate"] == ""
    assert "two completed participants" in gee["note"]
