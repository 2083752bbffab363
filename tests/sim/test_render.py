"""Render service: frames, videos (decoded back), metadata, pictures and the quick-look files."""

from __future__ import annotations

import dataclasses

import imageio.v3 as iio
import numpy as np
import pytest
from scipy import ndimage

from sim.episodes import Episodes
from sim.physics import PhysicsParams
from sim.scenario import LeaderFollowerConfig
from training.render.clip import (
    AGENT_COLOUR,
    BACKGROUND,
    FORMATS,
    GOAL_COLOUR,
    LEADER_COLOUR,
    QUESTION,
    REVIEW,
    TRAIL_SECONDS,
    VERSIONS,
    VIEW,
    VideoSpec,
    agent_radius_px,
    frame_positions,
    world_to_pixel,
)
from training.render.episode import render_episode
from training.render.figures import plot_paths, snapshot_strip
from training.render.frames import render_frames
from training.render.video import probe_metadata, write_poster, write_video

SIZE = 160


def synthetic(leader: int = 2, goal=(0.5, 0.9), radius: float = 0.14, steps: int = 50) -> Episodes:
    """Four agents far apart, each on its own straight line, so every disc is easy to find."""
    n = 4
    t = np.linspace(0.0, 1.0, steps + 1)[:, None]
    start = np.array([[-0.6, -0.6], [0.6, -0.6], [-0.6, 0.2], [0.6, 0.2]])
    end = start + np.array([[0.3, 0.4], [-0.2, 0.4], [0.3, 0.3], [-0.3, 0.35]])
    pos = (start[None] * (1 - t[..., None]) + end[None] * t[..., None]).astype(np.float32)[None]
    vel = np.zeros_like(pos)
    cfg = LeaderFollowerConfig(n_agents=n, physics=PhysicsParams(radius=radius))
    return Episodes(pos, vel, np.zeros((1, steps, n), np.int8), np.array([goal], np.float32),
                    np.array([leader]), np.array([[1, 2, 3, 4]]), "scripted_pd", 0, cfg.to_json())


def expected_centres(ep: Episodes, spec: VideoSpec, frame: int) -> np.ndarray:
    pix = world_to_pixel(frame_positions(ep.positions[0].astype(np.float64), spec.n_frames), spec.size)
    return pix[frame]  # (n, 2) continuous x, y


def disc_centres(frame: np.ndarray) -> np.ndarray:
    """Centroids (x, y, continuous pixel coordinates) of the coloured blobs in an RGB frame."""
    rgb = frame.astype(int)
    coloured = (np.abs(rgb[..., 2] - rgb[..., 0]) > 40) & (rgb.sum(-1) < 600)
    labels, count = ndimage.label(ndimage.binary_closing(coloured, iterations=2))
    centres = ndimage.center_of_mass(coloured, labels, range(1, count + 1))
    return np.array([(x + 0.5, y + 0.5) for y, x in centres])


def assert_centres(frame: np.ndarray, want: np.ndarray, tol: float) -> None:
    got = disc_centres(frame)
    assert got.shape == want.shape, f"found {len(got)} discs, expected {len(want)}"
    for w in want:
        assert np.linalg.norm(got - w, axis=1).min() <= tol, (w, got)


def colour_at(frame: np.ndarray, xy: np.ndarray, dy: float) -> np.ndarray:
    """Colour of the pixel ``dy`` pixels below a disc centre (inside the fill, below the number)."""
    return frame[int(np.floor(xy[1] + dy)), int(np.floor(xy[0]))].astype(float)


def test_frame_positions_keeps_endpoints_and_interpolates_linearly():
    pos = np.cumsum(np.random.default_rng(0).normal(size=(51, 3, 2)), axis=0)
    out = frame_positions(pos, 150)
    assert out.shape == (150, 3, 2)
    np.testing.assert_allclose(out[0], pos[0])
    np.testing.assert_allclose(out[-1], pos[-1])
    s = 37 * 50 / 149  # video frame 37 in physics steps
    i = int(s)
    np.testing.assert_allclose(out[37], pos[i] + (s - i) * (pos[i + 1] - pos[i]))


@pytest.mark.parametrize("kwargs", [{"size": 101}, {"size": 16}, {"fps": 0}, {"seconds": 0.0}, {"seconds": 0.01}])
def test_video_spec_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        VideoSpec(**kwargs)


def test_default_spec_is_five_seconds_at_30_fps_480px():
    spec = VideoSpec()
    assert (spec.size, spec.fps, spec.n_frames) == (480, 30, 150)


def test_rendered_disc_centres_are_where_the_episode_puts_them():
    ep = synthetic()
    spec = VideoSpec(size=SIZE)
    frames = render_frames(ep, 0, QUESTION, spec, frames=[0, 50, 149])
    assert frames.shape == (3, SIZE, SIZE, 3) and frames.dtype == np.uint8
    for frame, f in zip(frames, [0, 50, 149], strict=True):
        assert_centres(frame, expected_centres(ep, spec, f), tol=1.0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_written_video_decodes_with_frame_count_size_and_positions(tmp_path, fmt):
    ep = synthetic()
    spec = VideoSpec(size=SIZE)
    out = write_video(ep, 0, QUESTION, {fmt: tmp_path / f"q.{fmt}"}, spec)
    frames = iio.imread(out[fmt])
    assert frames.shape == (150, SIZE, SIZE, 3)
    for f in (0, 75, 149):
        assert_centres(frames[f], expected_centres(ep, spec, f), tol=2.0)
    assert not list(tmp_path.glob(".*.part"))


def test_question_frames_do_not_depend_on_leader_or_goal():
    spec = VideoSpec(size=SIZE, seconds=1.0, fps=10)
    a = render_frames(synthetic(leader=0, goal=(-0.5, 0.9)), 0, QUESTION, spec)
    b = render_frames(synthetic(leader=3, goal=(0.7, 0.9)), 0, QUESTION, spec)
    np.testing.assert_array_equal(a, b)


def test_question_discs_share_one_colour_and_the_goal_is_absent():
    ep = synthetic(leader=2, goal=(0.0, 0.9))
    spec = VideoSpec(size=SIZE)
    frame = render_frames(ep, 0, QUESTION, spec, frames=[75])[0]
    centres = expected_centres(ep, spec, 75)
    dy = 0.65 * agent_radius_px(ep, SIZE)
    colours = np.array([colour_at(frame, c, dy) for c in centres])
    np.testing.assert_array_equal(colours, np.broadcast_to(AGENT_COLOUR, colours.shape))
    for colour in (LEADER_COLOUR, GOAL_COLOUR):
        assert np.abs(frame.astype(int) - colour).sum(-1).min() > 90  # no pixel anywhere near it
    gx, gy = world_to_pixel(ep.goal[0], SIZE).astype(int)
    np.testing.assert_array_equal(frame[gy, gx], BACKGROUND)


def test_review_shows_the_leader_in_another_colour_and_the_goal():
    ep = synthetic(leader=2, goal=(0.0, 0.9))
    spec = VideoSpec(size=SIZE)
    frame = render_frames(ep, 0, REVIEW, spec, frames=[75])[0]
    dy = 0.65 * agent_radius_px(ep, SIZE)
    colours = np.array([colour_at(frame, c, dy) for c in expected_centres(ep, spec, 75)])
    for slot, colour in enumerate(colours):
        want = LEADER_COLOUR if slot == 2 else AGENT_COLOUR
        np.testing.assert_allclose(colour, want, atol=1)
    gx, gy = world_to_pixel(ep.goal[0], SIZE).astype(int)
    g = frame[gy, gx].astype(int)
    assert g[1] > g[0] + 30 and g[1] > g[2] + 30  # green goal marker


@pytest.mark.parametrize("fmt", FORMATS)
def test_decoded_videos_keep_the_colour_rules(tmp_path, fmt):
    ep = synthetic(leader=1)
    spec = VideoSpec(size=SIZE, seconds=1.0, fps=10)
    out = {v: write_video(ep, 0, v, {fmt: tmp_path / f"{v}.{fmt}"}, spec)[fmt] for v in VERSIONS}
    dy = 0.65 * agent_radius_px(ep, SIZE)
    centres = expected_centres(ep, spec, 5)
    question = iio.imread(out[QUESTION], index=5)
    review = iio.imread(out[REVIEW], index=5)
    q = np.array([colour_at(question, c, dy) for c in centres])
    r = np.array([colour_at(review, c, dy) for c in centres])
    # Lossy codecs move colours a little; the leader's colour is ~300 away (sum over channels).
    assert np.abs(q - AGENT_COLOUR).max() < 30, q
    assert np.abs(r[1] - LEADER_COLOUR).max() < 30 and np.abs(r[1] - r[0]).sum() > 200, r
    assert np.abs(np.delete(r, 1, axis=0) - AGENT_COLOUR).max() < 30, r


def test_files_carry_no_metadata_naming_algorithm_or_leader(tmp_path):
    ep = synthetic(leader=2)
    spec = VideoSpec(size=64, seconds=1.0, fps=10)
    for version in VERSIONS:
        paths = write_video(ep, 0, version, {f: tmp_path / f"{version}.{f}" for f in FORMATS}, spec)
        for path in paths.values():
            tags = probe_metadata(path)
            keys = {k.lower() for k, _ in tags}
            assert keys <= {"encoder", "duration", "major_brand", "minor_version", "compatible_brands",
                            "handler_name", "vendor_id"}, tags
            assert "title" not in keys and "comment" not in keys
            for _, value in tags:
                assert "scripted" not in value.lower() and "leader" not in value.lower()
            data = path.read_bytes().lower()
            assert b"scripted_pd" not in data and b"leader" not in data


def test_same_episode_gives_byte_identical_files(tmp_path):
    ep = synthetic()
    spec = VideoSpec(size=64, seconds=1.0, fps=10)
    a = write_video(ep, 0, REVIEW, {f: tmp_path / f"a.{f}" for f in FORMATS}, spec)
    b = write_video(ep, 0, REVIEW, {f: tmp_path / f"b.{f}" for f in FORMATS}, spec)
    for fmt in FORMATS:
        assert a[fmt].read_bytes() == b[fmt].read_bytes()


def test_poster_is_the_first_question_frame(tmp_path):
    ep = synthetic()
    spec = VideoSpec(size=96)
    path = write_poster(ep, 0, tmp_path / "p.png", spec)
    np.testing.assert_array_equal(iio.imread(path), render_frames(ep, 0, QUESTION, spec, frames=[0])[0])


def test_agents_at_the_wall_are_clipped_not_an_error():
    ep = synthetic()
    ep.positions[0, :, 0] = [1.07, 1.0]  # beyond the visible square
    frames = render_frames(ep, 0, REVIEW, VideoSpec(size=64, seconds=1.0, fps=10))
    assert frames.shape == (10, 64, 64, 3)


def test_pictures_are_written(tmp_path):
    ep = synthetic()
    paths = plot_paths(ep, 0, tmp_path / "paths.png")
    strip = snapshot_strip(ep, 0, tmp_path / "strip.png", times=[0.0, 2.5, 5.0])
    for path in (paths, strip):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    h, w = iio.imread(strip).shape[:2]
    assert w > 2 * h  # a strip of three panels
    with pytest.raises(ValueError, match="times"):
        snapshot_strip(ep, 0, tmp_path / "bad.png", times=[9.0])


def test_bad_index_and_version_are_clear_errors(tmp_path):
    ep = synthetic()
    with pytest.raises(ValueError, match="index"):
        render_frames(ep, 1)
    with pytest.raises(ValueError, match="version"):
        render_frames(ep, 0, "answer")
    with pytest.raises(ValueError, match="format"):
        write_video(ep, 0, QUESTION, {"avi": tmp_path / "x.avi"})
    with pytest.raises(ValueError, match="index"):
        plot_paths(ep, 3, tmp_path / "x.png")


def test_labels_other_than_slot_numbers_are_drawn():
    ep = synthetic()
    ep2 = dataclasses.replace(ep, labels=np.array([[4, 3, 2, 1]]))
    spec = VideoSpec(size=SIZE, seconds=1.0, fps=10)
    a = render_frames(ep, 0, QUESTION, spec, frames=[0])
    b = render_frames(ep2, 0, QUESTION, spec, frames=[0])
    assert not np.array_equal(a, b)


def test_render_episode_writes_every_file_under_descriptive_names(tmp_path):
    spec = VideoSpec(size=64, seconds=1.0, fps=10)
    paths = render_episode(synthetic(), 0, tmp_path, spec)
    names = {p.name for p in tmp_path.iterdir()}
    assert {"episode0_question.webm", "episode0_question.mp4", "episode0_review.webm", "episode0_review.mp4",
            "episode0_poster.png", "episode0_paths.png", "episode0_snapshots.png"} == names == {p.name for p in paths}


# ------------------------------------------------------------------------------------------ clutter

def _agent_mask(ep: Episodes, spec: VideoSpec, frames, pad: float) -> np.ndarray:
    """(F, size, size) True within ``pad`` pixels of a disc's edge, for each listed frame."""
    ys, xs = np.mgrid[0:spec.size, 0:spec.size] + 0.5
    r = agent_radius_px(ep, spec.size) + pad
    out = []
    for f in frames:
        c = expected_centres(ep, spec, f)
        out.append(((xs[None] - c[:, 0, None, None]) ** 2 + (ys[None] - c[:, 1, None, None]) ** 2 <= r * r).any(0))
    return np.stack(out)


def _trail_mask(ep: Episodes, spec: VideoSpec, f: int, pad: float) -> np.ndarray:
    """True near any place a disc has been over the last trail's worth of frames up to ``f``."""
    k = int(round(TRAIL_SECONDS * spec.fps)) + 1
    return _agent_mask(ep, spec, range(max(0, f - k), f + 1), pad).any(0)


def _clutter_spec(level: str, **kw) -> VideoSpec:
    return VideoSpec(size=SIZE, seconds=1.0, fps=10, clutter=level, clutter_seed=kw.pop("seed", 5), **kw)


@pytest.mark.parametrize("level", ["medium", "high"])
def test_clutter_changes_frames_only_outside_the_agents(level):
    ep = synthetic()
    plain = render_frames(ep, 0, QUESTION, _clutter_spec("none"))
    busy = render_frames(ep, 0, QUESTION, _clutter_spec(level))
    inside = _agent_mask(ep, _clutter_spec("none"), range(plain.shape[0]), pad=-1.0)
    np.testing.assert_array_equal(busy[inside], plain[inside])  # an agent hides what is under it
    changed = (busy != plain).any(-1) & ~inside
    assert changed.mean(axis=(1, 2)).min() > 0.005  # distractors in every frame
    # Some distractors drift: the difference from the plain frames is not the same in every frame.
    assert (changed[0] != changed[-1]).any()
    # Not agent-like: the agents are still the only coloured blobs, where the episode puts them.
    for f in (0, busy.shape[0] - 1):
        assert_centres(busy[f], expected_centres(ep, _clutter_spec(level), f), tol=1.0)
    none_again = render_frames(ep, 0, QUESTION, VideoSpec(size=SIZE, seconds=1.0, fps=10))
    np.testing.assert_array_equal(none_again, plain)  # "none" draws what it always drew


def test_more_clutter_draws_more_and_the_seed_moves_it():
    ep = synthetic()
    plain = render_frames(ep, 0, QUESTION, _clutter_spec("none"), frames=[0])[0]
    area = {}
    for level in ("medium", "high"):
        frame = render_frames(ep, 0, QUESTION, _clutter_spec(level), frames=[0])[0]
        area[level] = (frame != plain).any(-1).sum()
    assert area["high"] > area["medium"] > 0
    a = render_frames(ep, 0, QUESTION, _clutter_spec("high", seed=1), frames=[0])[0]
    b = render_frames(ep, 0, QUESTION, _clutter_spec("high", seed=2), frames=[0])[0]
    assert (a != b).any()


def test_question_and_review_share_the_distractors():
    ep = synthetic(goal=(0.5, 0.9))
    spec = _clutter_spec("high")
    none = _clutter_spec("none")
    threshold = 0.12 * SIZE / (2 * VIEW)
    gx, gy = world_to_pixel(ep.goal[0], SIZE)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    goal_zone = (xs - gx) ** 2 + (ys - gy) ** 2 <= (threshold + 3) ** 2
    question = render_frames(ep, 0, QUESTION, spec)
    review = render_frames(ep, 0, REVIEW, spec)
    plain_review = render_frames(ep, 0, REVIEW, none)
    for f in (0, 4, question.shape[0] - 1):
        away = ~goal_zone & ~_trail_mask(ep, spec, f, pad=3.0)
        np.testing.assert_array_equal(review[f][away], question[f][away])
        assert (review[f][away] != plain_review[f][away]).any()  # the review has them too


def test_clutter_keeps_the_question_blind_to_leader_and_goal():
    spec = _clutter_spec("high")
    a = render_frames(synthetic(leader=0, goal=(-0.5, 0.9)), 0, QUESTION, spec)
    b = render_frames(synthetic(leader=3, goal=(0.7, 0.9)), 0, QUESTION, spec)
    np.testing.assert_array_equal(a, b)


def test_cluttered_video_and_poster_are_written(tmp_path):
    ep = synthetic()
    spec = _clutter_spec("high")
    out = write_video(ep, 0, QUESTION, {"mp4": tmp_path / "q.mp4"}, spec)
    frames = iio.imread(out["mp4"])
    assert frames.shape == (10, SIZE, SIZE, 3)
    assert_centres(frames[5], expected_centres(ep, spec, 5), tol=2.0)
    poster = iio.imread(write_poster(ep, 0, tmp_path / "p.png", spec))
    np.testing.assert_array_equal(poster, render_frames(ep, 0, QUESTION, spec, frames=[0])[0])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"clutter": "lots"}, "clutter must be one of none, medium, high, got 'lots'"),
    ({"clutter": None}, "clutter must be one of"),
    ({"clutter": "high", "clutter_seed": -1}, "clutter_seed must be an integer >= 0"),
])
def test_bad_clutter_is_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        VideoSpec(**kwargs)
