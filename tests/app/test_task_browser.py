"""Issue 16 in real Chromium (Playwright): the points badge shows what the server gives.

- After a reload in the middle of a video the countdown does not start again at the top: it resumes
  from the server's clock, and once the stop is stored it shows the server's own figure, which is
  exactly what a right answer then scores (and the feedback explains the clamp).
- The badge sits outside the arena (no overlap with the video) in every state.
- After a wrong answer the badge and the feedback both say 0.
- No request of the session fails (the favicon included), the disabled Stop button is not a red
  block, and the confidence slider's "moved" flag is stored (required when the study says so).

The videos are MP4 only, as the default study builds them.
"""

from __future__ import annotations

import re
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

SECONDS = 5.0  # the authors' 5-s videos: 100 points, 20 fewer at each whole second
STEP = 20


@pytest.fixture(scope="module")
def five_second_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("five") / "set"
    # MP4 only, as the default study now builds: Chromium plays it (H.264) with no WebM beside it.
    write_fake_stimulus_set(root, ("scripted_pd",), demos=1, trials=2, seconds=SECONDS, fps=10,
                            size=96, formats=("mp4",))
    return root


@pytest.fixture
def five(tmp_path: Path, sqlite_url: str, five_second_set: Path) -> Iterator[tuple[Env, str]]:
    with serving(build_env(tmp_path, sqlite_url, five_second_set,
                           conditions='["scripted_pd"]')) as live:
        yield live


@pytest.fixture
def five_moving(tmp_path: Path, sqlite_url: str, five_second_set: Path) -> Iterator[tuple[Env, str]]:
    with serving(build_env(tmp_path, sqlite_url, five_second_set, conditions='["scripted_pd"]',
                           confidence="{ require_move = true }")) as live:
        yield live


def _badge(page) -> int:  # noqa: ANN001
    return int(page.locator("#countdown").inner_text())


def _badge_outside_the_video(page) -> None:  # noqa: ANN001
    badge = page.locator("#countdown").bounding_box()
    video = page.locator("#video").bounding_box()
    assert badge and video and video["width"] > 50
    apart = (badge["x"] + badge["width"] <= video["x"] or video["x"] + video["width"] <= badge["x"]
             or badge["y"] + badge["height"] <= video["y"]
             or video["y"] + video["height"] <= badge["y"])
    assert apart, f"the points badge {badge} covers the video {video}"


def _press_space_and_read(page) -> int:  # noqa: ANN001
    """Press space and read the badge in the same task: the page's own figure, before the
    server's answer to the stop can arrive."""
    return int(page.evaluate("""() => {
        document.dispatchEvent(new KeyboardEvent("keydown", {code: "Space", key: " ", bubbles: true}));
        return document.getElementById("countdown").textContent;
    }"""))


def _stored(env: Env) -> list[Answer]:
    with env.db.read() as s:
        return list(s.scalars(select(Answer).join(Trial, Trial.id == Answer.trial_id)
                              .order_by(Trial.position)))


def test_badge_shows_the_servers_points_through_a_reload(five, watched) -> None:  # noqa: ANN001
    env, base = five
    page = watched.page
    enter_direct(page, base)
    page.wait_for_selector("#trial-label:has-text('Practice 1 of 1')")

    # 1. A reload 2.5 s into the video: the countdown resumes from the server's clock.
    page.wait_for_selector("#stop:not([disabled])")
    assert _badge(page) == 100
    _badge_outside_the_video(page)
    page.wait_for_timeout(2500)
    page.reload()
    page.wait_for_selector("#trial-label:has-text('Practice 1 of 1')")
    page.wait_for_selector("#stop:not([disabled])")
    resumed = _badge(page)
    # The server's clock had run 2.5 s or more: 5 + 1 (grace) - 2.5 = 3.5 s at most -> 80.
    assert resumed <= 100 - STEP, f"after the reload the countdown restarted at {resumed}"
    _badge_outside_the_video(page)
    page.wait_for_timeout(300)
    estimate = _press_space_and_read(page)
    page.wait_for_selector("#countdown[data-source=server]")
    shown = _badge(page)
    assert abs(estimate - shown) <= STEP and shown <= resumed
    leader = current_leader(env)
    page.click(f"#choices button[data-label='{leader}']")
    page.click("#submit")
    page.wait_for_selector("#feedback:not(.hidden)")
    text = page.locator("#feedback-text").inner_text()
    (demo,) = _stored(env)
    assert demo.correct and demo.clamped and demo.is_demo
    assert demo.score == shown, f"the badge showed {shown}, the server gave {demo.score}"
    assert f"Practice: {demo.score} points" in text and _badge(page) == demo.score
    note = page.locator("#feedback-note")
    assert note.is_visible() and "first shown" in note.inner_text()
    assert demo.confidence_moved is False  # the slider was left at its start (allowed by default)
    _badge_outside_the_video(page)

    # 3. A wrong answer: the badge had the stop's points, then agrees with the feedback's 0.
    page.click("#next")
    page.wait_for_function("() => document.getElementById('trial-label').textContent.startsWith('Video 1 of 2')")
    page.wait_for_selector("#stop:not([disabled])")
    page.wait_for_timeout(400)
    _press_space_and_read(page)
    page.wait_for_selector("#countdown[data-source=server]")
    at_stop = _badge(page)
    assert at_stop >= 100 - STEP  # stopped within the first second or so
    stop_button = page.locator("#stop")
    assert stop_button.is_disabled()
    red = "rgb(179, 38, 30)"  # --bad, the enabled Stop button's colour
    assert stop_button.evaluate("b => getComputedStyle(b).backgroundColor") != red, \
        "the disabled Stop button is still a red block"
    leader = current_leader(env)
    page.click(f"#choices button[data-label='{1 if leader != 1 else 2}']")
    slider = page.locator("#confidence")
    slider.focus()
    page.keyboard.press("ArrowRight")
    page.click("#submit")
    page.wait_for_selector("#feedback:not(.hidden)")
    text = page.locator("#feedback-text").inner_text()
    assert "Wrong." in text and "Points: 0." in text
    assert _badge(page) == 0, "after a wrong answer the badge still shows the stop's points"
    assert not page.locator("#feedback-note").is_visible()
    _badge_outside_the_video(page)
    wrong = _stored(env)[1]
    assert not wrong.correct and wrong.score == 0 and wrong.confidence == 51
    assert wrong.confidence_moved is True
    # Every request of the session succeeded: no missing favicon, no failed media.
    assert watched.problems == []


def test_a_study_can_require_moving_the_slider(five_moving, watched) -> None:  # noqa: ANN001
    env, base = five_moving
    page = watched.page
    enter_direct(page, base)
    page.wait_for_selector("#stop:not([disabled])")
    page.wait_for_timeout(300)
    page.keyboard.press("Space")
    page.wait_for_selector("#choices button")
    page.click("#choices button[data-label='3']")
    submit = page.locator("#submit")
    assert submit.is_disabled() and page.locator("#confidence-hint").is_visible()
    page.keyboard.press("Space")  # nothing happens: the answer waits for the slider
    assert not _stored(env)
    slider = page.locator("#confidence")
    slider.focus()
    page.keyboard.press("ArrowLeft")
    page.keyboard.press("ArrowRight")  # back at the start value, but moved
    assert submit.is_enabled() and not page.locator("#confidence-hint").is_visible()
    submit.click()
    page.wait_for_selector("#feedback:not(.hidden)")
    (answer,) = _stored(env)
    assert answer.confidence == 50 and answer.confidence_moved is True
    assert re.search(r"Practice: \d+ points", page.locator("#feedback-text").inner_text())
    assert watched.problems == []
