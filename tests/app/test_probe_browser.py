"""A probe trial in Chromium, on SQLite and PostgreSQL: the participant drags the probe into a
robot; the stored trajectory shows the push, the review replays the whole trial with the leader
and the goal, and the score is the server's."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch
from sqlalchemy import select

from app.probe.storage import load_record, record_path, summary
from app.storage.models import Answer
from sim.probe import PROBE_START, resimulate
from sim.scenario import LeaderFollowerConfig
from tests.app.chromium import current_leader, enter_direct, launch, playwright_api
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.live_server import serving
from tests.app.study_env import build_env
from training.controllers import load_controller

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def five_second_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("probe-browser") / "set"
    write_fake_stimulus_set(root, ("scripted_pd",), demos=0, trials=1, seconds=5.0)
    return root


def _to_page(canvas_box: dict, xy: np.ndarray, view: float = 1.08) -> tuple[float, float]:
    scale = canvas_box["width"] / (2 * view)
    return (float(canvas_box["x"] + (xy[0] + view) * scale),
            float(canvas_box["y"] + (view - xy[1]) * scale))


def test_drag_the_probe_into_a_robot(tmp_path: Path, db_url: str, five_second_set: Path) -> None:
    pw_api = playwright_api()
    env = build_env(tmp_path, db_url, five_second_set, conditions='["scripted_pd"]', demos=0,
                    trials=1, mode='"probe"')
    with serving(env) as (env, base), pw_api.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_context(viewport={"width": 1100, "height": 900}).new_page()
        page.set_default_timeout(20_000)
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        enter_direct(page, base)
        page.wait_for_selector("#probe-canvas:not(.hidden)")
        page.wait_for_selector("#stop:not([disabled])")  # the first frame came: the run is live
        loop = env.client.app.state.probe
        (run,) = loop.engine.runs.values()
        box = page.locator("#probe-canvas").bounding_box()
        # Grab the probe and drag it to the nearest robot, then on through it.
        robots = run.frames[run.step][:-1]
        probe = run.frames[run.step][-1]
        nearest = robots[np.argmin(np.linalg.norm(robots - probe, axis=-1))]
        through = nearest + 0.25 * (nearest - probe) / np.linalg.norm(nearest - probe)
        page.mouse.move(*_to_page(box, probe))
        page.mouse.down()
        for w in np.linspace(0, 1, 8):
            page.mouse.move(*_to_page(box, probe + w * (through - probe)))
            page.wait_for_timeout(40)
        deadline = time.time() + 4.0
        while time.time() < deadline and run.step < run.steps - 5:
            bodies = run.frames[run.step]
            if np.linalg.norm(bodies[:-1] - bodies[-1], axis=-1).min() < 0.105 and run.step > 5:
                break
            page.wait_for_timeout(50)
        page.wait_for_timeout(600)  # keep pushing a little
        page.mouse.up()
        page.keyboard.press("Space")
        page.wait_for_selector("#choices button")
        page.wait_for_function("() => document.getElementById('countdown').dataset.source === 'server'")
        shown_points = int(page.locator("#countdown").inner_text())
        leader = current_leader(env)
        page.click(f"#choices button[data-label='{leader}']")
        page.click("#submit")
        page.wait_for_selector("#feedback:not(.hidden)")
        assert f"The leader was {leader}" in page.locator("#feedback-text").inner_text()
        page.wait_for_function("() => document.getElementById('probe-canvas').dataset.review === 'done'",
                               timeout=15_000)
        with env.db.read() as s:
            answer = s.scalars(select(Answer)).one()
            assert answer.correct and answer.score == shown_points > 0
        record = load_record(record_path(env.settings.data_dir, "test-study", run.token))
        review_step = int(page.locator("#probe-canvas").get_attribute("data-review-step"))
        assert review_step == record["stopped_step"] == len(record["probe"]) - 1
        assert summary(record)["probe_contacts"] >= 1 and summary(record)["probe_touched"]
        # The push: the same episode with the probe parked where it started leaves the touched
        # robot elsewhere.
        steps = len(record["targets"])
        parked = torch.tensor([PROBE_START] * steps, dtype=torch.float32)
        alone, _, _ = resimulate(load_controller("scripted_pd"), LeaderFollowerConfig(goal_at_top=True),
                                 record["seed"], parked)
        untouched = alone.numpy()[:, record["order"]]
        touched = [list(record["labels"]).index(int(v)) for v in summary(record)["probe_touched"].split()]
        moved = np.linalg.norm(record["positions"][:, touched] - untouched[:, touched], axis=-1).max()
        assert moved > 0.03
        browser.close()
        assert not errors, errors
