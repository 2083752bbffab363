"""Issue 44 §3: a catch video cannot be told apart by its size. Every catch question video is
padded (an MP4's top-level ``free`` box, a WebM's trailing ``Void`` element) to a size among its
condition's scored question videos of that format, the same size again on a resumed build, and
the padded files still play in Chromium."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.app.chromium import AUTOPLAY, launch, playwright_api
from training.render.padding import FREE, mp4_boxes, pad_mp4, pad_webm, padding_target, webm_segment
from training.render.stimuli import build_stimulus_set

SMALL = {"demos": 0, "trials": 6, "catch": 2, "n_agents": 4, "seed": 11, "size": 96,
         "seconds": 2.0, "fps": 10, "formats": ("mp4",), "workers": 1, "progress": False}
BOTH = {**SMALL, "formats": ("mp4", "webm")}
CONDITIONS = [{"name": f"scripted_pd-{level}", "algorithm": "scripted_pd", "n_agents": 4,
               "clutter": level, "seconds": 2.0} for level in ("none", "high")]


def _sizes(root: Path, fmt: str = "mp4") -> tuple[dict[str, list[int]],
                                                  dict[str, list[tuple[str, int]]]]:
    """Per condition: the scored question videos' sizes, and the catch ones' (name, size)."""
    manifest = json.loads((root / "manifest.json").read_text())
    scored: dict[str, list[int]] = {}
    catch: dict[str, list[tuple[str, int]]] = {}
    for s in manifest["stimuli"]:
        name = s["files"]["question"][fmt]
        size = (root / "media" / name).stat().st_size
        place = s.get("condition", s["algorithm"])
        if s["role"] == "trial":
            scored.setdefault(place, []).append(size)
        elif s["role"] == "catch":
            catch.setdefault(place, []).append((name, size))
    return scored, catch


@pytest.fixture(scope="module")
def factor_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("padded") / "set"
    build_stimulus_set(root, ["scripted_pd"], conditions=CONDITIONS, **BOTH)
    return root


@pytest.mark.parametrize("fmt", ["mp4", "webm"])
def test_catch_sizes_fall_among_their_conditions_scored_sizes(factor_set: Path, fmt: str) -> None:
    scored, catch = _sizes(factor_set, fmt)
    assert set(catch) == set(scored) == {c["name"] for c in CONDITIONS}
    for place, files in catch.items():
        low, high = min(scored[place]), max(scored[place])
        for name, size in files:
            assert low <= size <= high, f"{place}: catch {name} is {size} B, scored {low}-{high} B"
            data = (factor_set / "media" / name).read_bytes()
            padded = (mp4_boxes(data)[-1][0] == FREE if fmt == "mp4"
                      else webm_segment(data)[3] is not None)
            assert padded and size in scored[place]  # padded to a scored size
    # A resumed build keeps every file as it is: the padding is drawn from the seed.
    before = {p.name: p.read_bytes() for p in (factor_set / "media").iterdir()}
    build_stimulus_set(factor_set, ["scripted_pd"], conditions=CONDITIONS, **BOTH)
    assert {p.name: p.read_bytes() for p in (factor_set / "media").iterdir()} == before


def test_a_plain_sets_catch_videos_fit_every_algorithm(tmp_path: Path) -> None:
    root = tmp_path / "set"
    build_stimulus_set(root, ["scripted_pd", "random"], **SMALL)
    scored, catch = _sizes(root)
    (files,) = catch.values()  # a plain set's catch stimuli are shown in every condition
    low = max(min(sizes) for sizes in scored.values())
    high = min(max(sizes) for sizes in scored.values())
    for _, size in files:
        assert (low <= size <= high) if low <= high else size in {s for v in scored.values() for s in v}


def test_the_target_is_drawn_from_the_seed_among_eligible_sizes() -> None:
    groups = [[100, 200, 300, 400], [250, 350, 450]]
    picks = {padding_target(120, groups, seed, (1, 0)) for seed in range(40)}
    assert picks <= {250, 300, 350, 400} and len(picks) > 1  # within both ranges, above 128
    assert padding_target(120, groups, 3, (1, 0)) == padding_target(120, groups, 3, (1, 0))
    assert padding_target(500, groups, 3, (1, 0)) == 500  # already larger: left as it is


def test_padding_refuses_what_is_not_an_mp4(tmp_path: Path) -> None:
    bad = tmp_path / "x.mp4"
    bad.write_bytes(b"\x1aE\xdf\xa3 not an mp4 at all")
    with pytest.raises(ValueError, match="MP4"):
        pad_mp4(bad, 1000)
    bad.write_bytes(b"\x00\x00\x00\x18ftypisom not a webm")
    with pytest.raises(ValueError, match="WebM"):
        pad_webm(bad, 1000)


@pytest.mark.browser
@pytest.mark.slow
def test_padded_catch_videos_play_in_chromium(factor_set: Path) -> None:
    names = [name for fmt in ("mp4", "webm") for files in _sizes(factor_set, fmt)[1].values()
             for name, _ in files]
    page_file = factor_set / "media" / "play.html"
    page_file.write_text("<!doctype html><body>" + "".join(
        f'<video id="v{i}" src="{name}" muted playsinline preload="auto"></video>'
        for i, name in enumerate(names)) + "</body>")
    api = playwright_api()
    with api.sync_playwright() as pw:
        browser = launch(pw, AUTOPLAY, "--allow-file-access-from-files")
        page = browser.new_page()
        page.goto(page_file.as_uri())
        for i, name in enumerate(names):
            played = page.evaluate("""(id) => new Promise((done) => {
                const v = document.getElementById(id);
                const fail = () => done({ok: false, error: v.error && v.error.code});
                v.addEventListener("error", fail);
                const go = () => v.play().then(() => {
                    (function wait() {
                        if (v.currentTime > 0) { done({ok: true, t: v.currentTime, d: v.duration}); }
                        else { setTimeout(wait, 20); }
                    })();
                }, fail);
                if (v.readyState >= 3) { go(); } else { v.addEventListener("canplay", go, {once: true}); }
                setTimeout(() => done({ok: false, error: "timeout"}), 15000);
            })""", f"v{i}")
            assert played["ok"], f"{name} did not play: {played}"
            assert played["d"] == pytest.approx(2.0, abs=0.2)
        browser.close()
