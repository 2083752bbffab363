"""Chromium through Playwright for the browser tests: the browser, a page that records what went
wrong on it, and a participant's way in, answer and way out on the study's pages."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import select

from app.storage.models import Answer, Trial
from tests.app.needs import CHROMIUM, missing

__all__ = ["Watched", "current_leader", "enter_direct", "finish", "launch", "play_and_answer",
           "playwright_api", "shown_trial", "watched_page"]

AUTOPLAY = "--autoplay-policy=no-user-gesture-required"


def playwright_api():  # noqa: ANN201
    """``playwright.sync_api``, or a skip (a failure under CI) when it or Chromium is missing."""
    if not (Path(CHROMIUM).is_file() and os.access(CHROMIUM, os.X_OK)):
        missing(f"Chromium is not installed at {CHROMIUM} (apt-get install -y chromium, or set "
                f"LEADERID_CHROMIUM)")
    try:
        import playwright.sync_api
    except ImportError as exc:
        missing(f"Playwright for Python is not installed ({exc}; pip install -e '.[test]')")
    return playwright.sync_api


def launch(pw, *extra_args: str):  # noqa: ANN001, ANN201
    """Headless Chromium of ``CHROMIUM`` with ``extra_args``."""
    return pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
        "--no-sandbox", "--disable-gpu", "--disable-background-networking", *extra_args])


class Watched:
    """A Chromium page that records JavaScript errors, console errors and failed requests."""

    def __init__(self, page) -> None:  # noqa: ANN001
        self.page = page
        self.problems: list[str] = []
        page.on("pageerror", lambda exc: self.problems.append(f"page error: {exc}"))
        page.on("console", lambda msg: msg.type == "error" and self.problems.append(
            f"console error: {msg.text}"))
        page.on("response", lambda r: r.status >= 400 and self.problems.append(
            f"{r.status} {r.url}"))


@contextmanager
def watched_page() -> Iterator[Watched]:
    """A watched page (1100 x 900, videos play without a gesture) for the block."""
    with playwright_api().sync_playwright() as pw:
        browser = launch(pw, AUTOPLAY)
        page = browser.new_context(viewport={"width": 1100, "height": 900}).new_page()
        page.set_default_timeout(20_000)
        yield Watched(page)
        browser.close()


def shown_trial(env: Any) -> tuple[int, str, int]:
    """(leader, stimulus role, block) of the trial the participant is shown now (issued, not yet
    answered), read from the database."""
    with env.db.read() as s:
        trial = s.scalars(select(Trial).outerjoin(Answer, Answer.trial_id == Trial.id)
                          .where(Trial.issued_at.is_not(None), Answer.id.is_(None))).one()
        return trial.stimulus.leader_label, trial.stimulus.role, trial.block


def current_leader(env: Any) -> int:
    """The leader of the trial the participant is shown now."""
    return shown_trial(env)[0]


def enter_direct(page, base: str) -> None:  # noqa: ANN001
    """From the study's direct link through consent and the instructions check to the task."""
    page.goto(f"{base}/study/test-study")
    page.click("#start")
    page.click("#agree")
    page.wait_for_selector("#check")
    page.check("input[name=q_stop][value='0']")
    page.click("#check-submit")
    page.wait_for_selector("#task")


def play_and_answer(page, how: str, label: int, slider_steps: int) -> str:  # noqa: ANN001
    """Stop the playing video (``how``: "space", "button", or "wait" for its end), choose ``label``,
    move the slider ``slider_steps`` to the right and submit; returns the feedback's text."""
    page.wait_for_selector("#stop:not([disabled])")  # the video is playing
    if how == "space":
        page.wait_for_timeout(300)
        page.keyboard.press("Space")
    elif how == "button":
        page.wait_for_timeout(600)
        page.click("#stop")
    # how == "wait": let the video run to its end
    page.wait_for_selector("#choices button")
    buttons = page.locator("#choices button")
    assert buttons.count() == 6
    page.click(f"#choices button[data-label='{label}']")
    slider = page.locator("#confidence")
    assert slider.input_value() == "50"
    slider.focus()
    for _ in range(slider_steps):
        page.keyboard.press("ArrowRight")
    page.click("#submit")
    page.wait_for_selector("#feedback:not(.hidden)")
    text = page.locator("#feedback-text").inner_text()
    page.wait_for_function("() => !document.getElementById('video').paused || "
                           "document.getElementById('video').ended")
    return text


def finish(page, text: str = "The leader moved first.") -> str:  # noqa: ANN001
    """Answer the questionnaire with ``text``; returns the completion code the end page shows."""
    page.wait_for_selector("#questionnaire")
    page.fill("#a_differences", text)
    page.click("#finish")
    page.wait_for_selector("#completion-code")
    return page.locator("#completion-code").inner_text().strip()
