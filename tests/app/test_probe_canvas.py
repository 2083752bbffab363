"""The probe canvas draws the arena as the videos do: the same frame drawn by static/probe.js in
Chromium and by training.render (the question version) differ only by antialiasing and the font."""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest
from PIL import Image

from app.paths import STATIC_DIR
from app.probe.look import question_look
from sim.rollout import rollout
from sim.scenario import LeaderFollowerConfig
from tests.app.chromium import launch, playwright_api
from training.controllers import load_controller
from training.render.clip import AGENT_COLOUR, BACKGROUND, VideoSpec, world_to_pixel
from training.render.frames import render_frames

pytestmark = [pytest.mark.browser]


def test_canvas_frame_matches_the_video_frame() -> None:
    pw_api = playwright_api()
    size = 480
    episodes = rollout(load_controller("scripted_pd"), LeaderFollowerConfig(goal_at_top=True), 1, 5)
    frame = 30
    video = render_frames(episodes, 0, "question", VideoSpec(size=size, fps=10, seconds=5.1),
                          frames=[frame])[0].astype(np.float64)
    positions = episodes.positions[0, frame].astype(np.float64)
    labels = [int(v) for v in episodes.labels[0]]
    script = (STATIC_DIR / "probe.js").read_text()
    with pw_api.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page()
        page.set_content(f"<canvas id=c></canvas><script>{script}</script>")
        data_url = page.evaluate(
            """([look, robots, labels]) => {
                 const p = new window.LeaderidProbe.Painter(document.getElementById('c'), look);
                 p.arena();
                 robots.forEach((r, i) => p.robot(r, labels[i], null));
                 return document.getElementById('c').toDataURL('image/png');
               }""", [question_look(size), positions.tolist(), labels])
        browser.close()
    canvas = np.asarray(Image.open(io.BytesIO(base64.b64decode(data_url.split(",", 1)[1]))).convert("RGB"),
                        dtype=np.float64)
    assert canvas.shape == video.shape
    diff = np.abs(canvas - video)
    assert diff.mean() < 1.0, json.dumps({"mean": diff.mean()})  # the same picture
    assert (diff.max(axis=-1) > 60).mean() < 0.003  # only edge and glyph pixels differ much
    # Disc rims and the floor are the videos' colours exactly.
    for x, y in world_to_pixel(positions, size):
        r = 0.05 * size / 2.16
        rim = canvas[int(y), int(x + 0.75 * r)]
        assert np.abs(rim - AGENT_COLOUR).max() <= 2
    assert np.abs(canvas[240, 20] - BACKGROUND).max() == 0
