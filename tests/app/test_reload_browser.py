"""Issue 44 §2 in real Chromium (Playwright): a reload in the middle of a video gains nothing and
shows no jump. At several moments of a trial (early, in the middle, late, and after the video's
end) the participant reloads: the video plays on where the server's clock is (never earlier than
it was), the badge never shows more than before the reload and only counts down, and the stored
score of a right answer is at most the badge before the reload and exactly what the stop showed,
with no grace second on top of the server's clock."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from app.storage.models import Answer, Trial
from tests.app.chromium import current_leader, enter_direct
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.live_server import serving
from tests.app.study_env import Env, build_env

pytestmark = [pytest.mark.browser, pytest.mark.slow]

SECONDS = 5.0
# Milliseconds into each trial's video at which the page is reloaded (the last is past the end).
MOMENTS = (600, 1800, 3200, 5600)
READ = """() => ({badge: parseInt(document.getElementById("countdown").textContent, 10),
                  time: document.getElementById("video").currentTime,
                  source: document.getElementById("countdown").dataset.source || "page"})"""


@pytest.fixture(scope="module")
def reload_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reload") / "set"
    write_fake_stimulus_set(root, ("scripted_pd",), demos=1, trials=3, seconds=SECONDS, fps=10,
                            size=96, formats=("mp4",))
    return root


@pytest.fixture
def live(tmp_path: Path, sqlite_url: str, reload_set: Path) -> Iterator[tuple[Env, str]]:
    with serving(build_env(tmp_path, sqlite_url, reload_set, conditions='["scripted_pd"]',
                           trials=3)) as found:
        yield found


def _label(i: int) -> str:
    return "Practice 1 of 1" if i == 0 else f"Video {i} of 3"


def _answer(env: Env, position: int) -> tuple[Answer, Trial]:
    with env.db.read() as s:
        return s.execute(select(Answer, Trial).join(Trial, Trial.id == Answer.trial_id)
                         .where(Trial.position == position)).one()


def _badges_for(page, ms: int) -> list[int]:  # noqa: ANN001
    """The badge every animation frame for ``ms``."""
    return page.evaluate("""(ms) => new Promise((done) => {
        const seen = [], end = performance.now() + ms;
        (function read() {
            seen.push(parseInt(document.getElementById("countdown").textContent, 10));
            if (performance.now() < end) { requestAnimationFrame(read); } else { done(seen); }
        })();
    })""", ms)


def test_reloads_mid_video_gain_nothing(live, watched) -> None:  # noqa: ANN001
    env, base = live
    page = watched.page
    rule = env.definition.score
    enter_direct(page, base)
    for i, moment in enumerate(MOMENTS):
        page.wait_for_selector(f"#trial-label:has-text('{_label(i)}')")
        page.wait_for_selector("#stop:not([disabled])")
        page.wait_for_timeout(moment)
        before = page.evaluate(READ)
        page.reload()
        page.wait_for_selector(f"#trial-label:has-text('{_label(i)}')")
        leader = current_leader(env)
        if moment / 1000 >= SECONDS:
            # Past the end by the server's clock: straight to the choice, with nothing to gain.
            page.wait_for_selector("#choices button")
            after = page.evaluate(READ)
            assert after["badge"] == 0 and after["time"] >= before["time"]
        else:
            page.wait_for_selector("#stop:not([disabled])")
            after = page.evaluate(READ)
            assert after["time"] >= before["time"] - 0.05, \
                f"reload at {moment} ms: the video went back from {before['time']} to {after['time']}"
            assert after["badge"] <= before["badge"], (moment, before, after)
            seen = _badges_for(page, 400)
            assert max(seen) <= before["badge"] and seen == sorted(seen, reverse=True), seen
            page.keyboard.press("Space")
            page.wait_for_selector("#countdown[data-source=server]")
        shown = page.evaluate(READ)["badge"]
        assert shown <= before["badge"]
        page.click(f"#choices button[data-label='{leader}']")
        page.click("#submit")
        page.wait_for_selector("#feedback:not(.hidden)")
        answer, trial = _answer(env, i)
        assert answer.correct and answer.score == shown <= before["badge"]
        assert trial.issue_count == 2 and trial.reissued_at is not None
        if answer.server_stop_elapsed_ms is not None:
            # The time left scored is at most the server's clock at the stop, no grace on top.
            assert answer.time_left_used <= SECONDS - answer.server_stop_elapsed_ms / 1000 + 1e-9
        assert answer.score == rule.points(True, answer.time_left_used, SECONDS)
        page.click("#next")
    page.wait_for_selector("#questionnaire")
    assert watched.problems == []
