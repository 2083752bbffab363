"""Episodes to pictures and videos: study clips (WebM VP9 + MP4 H.264), path plots, snapshot strips.

Two versions of every clip:

- ``question``: every agent the same colour, the goal hidden, each agent's display number drawn on
  it. Agents are drawn in display-slot order, a random permutation that does not depend on who
  leads, so overlaps cannot give the leader away; the frames do not depend on ``leader`` or
  ``goal`` at all (the tests check exactly that).
- ``review``: the leader in another colour, the goal (its success zone) shown, short trails.

Visual clutter (``VideoSpec(clutter="medium" | "high", clutter_seed=S)``) adds distractor shapes
to both versions, the same ones in each: thin bars, small squares and large rings in muted,
non-agent colours, some static (baked into the background once) and some drifting (a
premultiplied sprite per quarter-pixel phase, blitted under the agents like an agent's). Their
layout follows from ``clutter_seed`` alone, never from the leader or the goal; ``"none"`` (the
default) draws exactly what it drew before.

The 51 physics frames (10 Hz) are stretched over ``seconds`` × ``fps`` video frames by linear
interpolation, which is exact for this integrator: ``p[t+1] = p[t] + v[t+1]·dt``, so an agent moves
at constant velocity within a step. The first and last video frames are the first and last
physics frames.

Frames are rasterised with numpy: every agent is a premultiplied sprite (disc, edge, number)
cached per label and quarter-pixel phase, blitted onto a cached background. Videos are rendered
straight into yuv420p planes (BT.601, tagged as such), so ffmpeg (from imageio-ffmpeg) only
encodes; one ffmpeg process writes all requested formats from one pass over the frames. Files
carry no metadata beyond what the muxers must write (``-map_metadata -1``, bitexact: no encoder
version, no date, no title), and the same episode always gives byte-identical files.

``python -m training.render.draw`` rolls out a random team and writes a short clip of each version plus the
pictures, for a quick look by hand.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.episodes import Episodes

__all__ = [
    "QUESTION", "REVIEW", "VERSIONS", "FORMATS", "RENDER_VERSION", "VideoSpec", "VIEW",
    "AGENT_COLOUR", "LEADER_COLOUR", "GOAL_COLOUR", "BACKGROUND", "frame_positions", "world_to_pixel",
    "agent_radius_px", "render_frames", "write_video", "write_poster", "probe_metadata", "plot_paths",
    "snapshot_strip", "render_episode", "main", "CLUTTER_LEVELS", "clutter_layout",
]

QUESTION, REVIEW = "question", "review"
VERSIONS = (QUESTION, REVIEW)
FORMATS = ("webm", "mp4")
RENDER_VERSION = 1
"""Bumped whenever the look of the frames changes, so that stimulus sets re-render."""

VIEW = 1.08
"""Half-width of the square of the world that is shown (walls at ±1, agents may touch them)."""

BACKGROUND = (250, 250, 247)
OUTSIDE = (228, 228, 223)
WALL_COLOUR = (160, 160, 152)
AGENT_COLOUR = (62, 110, 180)
AGENT_EDGE = (30, 58, 102)
LEADER_COLOUR = (224, 100, 36)
LEADER_EDGE = (128, 52, 12)
TEXT_COLOUR = (255, 255, 255)
GOAL_COLOUR = (40, 150, 70)
TRAIL_SECONDS = 0.5
"""Trail length in seconds of video."""

CLUTTER_LEVELS = ("none", "medium", "high")
_CLUTTER_COUNTS = {"none": (0, 0), "medium": (7, 2), "high": (16, 4)}  # (static, drifting) shapes
# Muted greys, sage, sand and mauve: far from the agents' blue and the leader's orange.
CLUTTER_COLOURS = ((178, 178, 172), (168, 186, 166), (204, 190, 160), (196, 172, 186))
_CLUTTER_OPACITY = 0.7
# Drifting distractors move on a whole-pixel grid (4 sprites each instead of an agent's 64): they
# are slow and faint, and building sub-pixel sprites for them cost more than the whole frame loop.
_CLUTTER_PHASES = 1

_PHASES = 4  # sprite positions are quantised to 1/4 pixel
_YUV = np.array([[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5], [0.5, -0.418688, -0.081312]])
_YUV_SCALE = np.array([219.0, 224.0, 224.0]) / 255.0
_YUV_OFFSET = np.array([16.0, 128.0, 128.0])
_COLOUR_TAGS = ["-colorspace", "smpte170m", "-color_primaries", "smpte170m", "-color_trc", "smpte170m",
                "-color_range", "tv"]


@dataclass(frozen=True)
class VideoSpec:
    """Size and timing of a clip: ``size`` × ``size`` pixels, ``seconds`` long at ``fps``; distractor
    shapes at ``clutter`` level laid out by ``clutter_seed``."""

    size: int = 480
    fps: int = 30
    seconds: float = 5.0
    clutter: str = "none"
    clutter_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.size, int) or self.size < 32 or self.size > 4096 or self.size % 2:
            raise ValueError(f"video size must be an even number of pixels in 32..4096 (yuv420p needs even sizes), got {self.size!r}")
        if not isinstance(self.fps, int) or not 1 <= self.fps <= 120:
            raise ValueError(f"fps must be an integer in 1..120, got {self.fps!r}")
        if not 0 < float(self.seconds) <= 120 or round(self.seconds * self.fps) < 2:
            raise ValueError(f"seconds must be in (0, 120] and give at least 2 frames at {self.fps} fps, got {self.seconds!r}")
        if self.clutter not in CLUTTER_LEVELS:
            raise ValueError(f"clutter must be one of {', '.join(CLUTTER_LEVELS)}, got {self.clutter!r}")
        if isinstance(self.clutter_seed, bool) or not isinstance(self.clutter_seed, int | np.integer) or self.clutter_seed < 0:
            raise ValueError(f"clutter_seed must be an integer >= 0, got {self.clutter_seed!r}")

    @property
    def n_frames(self) -> int:
        return int(round(self.seconds * self.fps))


# --------------------------------------------------------------------------------------- geometry

def frame_positions(positions: np.ndarray, n_frames: int) -> np.ndarray:
    """Physics frames ``(T+1, n, 2)`` → video frames ``(n_frames, n, 2)``, endpoints kept."""
    t_max = positions.shape[0] - 1
    s = np.linspace(0.0, t_max, n_frames)
    i0 = np.minimum(np.floor(s).astype(np.int64), max(t_max - 1, 0))
    w = (s - i0)[:, None, None]
    i1 = np.minimum(i0 + 1, t_max)
    return positions[i0] * (1.0 - w) + positions[i1] * w


def world_to_pixel(xy: np.ndarray, size: int) -> np.ndarray:
    """World ``(..., 2)`` → continuous pixel coordinates ``(..., 2)`` (x right, y down; pixel i spans [i, i+1))."""
    xy = np.asarray(xy, dtype=np.float64)
    scale = size / (2.0 * VIEW)
    return np.stack([(xy[..., 0] + VIEW) * scale, (VIEW - xy[..., 1]) * scale], axis=-1)


def _config(episodes: Episodes) -> dict:
    try:
        return json.loads(episodes.config_json or "{}")
    except json.JSONDecodeError:
        return {}


def agent_radius_px(episodes: Episodes, size: int) -> float:
    """The agents' physical radius (0.05 by default) in pixels at this video size."""
    radius = float(_config(episodes).get("physics", {}).get("radius", 0.05))
    return radius * size / (2.0 * VIEW)


def _check_index(episodes: Episodes, index: int) -> int:
    if not isinstance(index, int | np.integer) or not 0 <= int(index) < episodes.n_episodes:
        raise ValueError(f"episode index must be in 0..{episodes.n_episodes - 1}, got {index!r}")
    return int(index)


def _check_version(version: str) -> str:
    if version not in VERSIONS:
        raise ValueError(f"version must be one of {', '.join(VERSIONS)}, got {version!r}")
    return version


# ------------------------------------------------------------------------------------- rasterising

def _coverage(xs: np.ndarray, ys: np.ndarray, cx: float, cy: float, r: float) -> np.ndarray:
    """Antialiased coverage of a disc on a grid of pixel-centre coordinates (1-pixel ramp)."""
    d = np.sqrt((xs - cx) ** 2 + (ys - cy) ** 2)
    return np.clip(r + 0.5 - d, 0.0, 1.0)


def _over(premul: np.ndarray, alpha: np.ndarray, colour: Sequence[int], a: np.ndarray) -> None:
    """Composite a flat colour with coverage ``a`` over a premultiplied image, in place."""
    premul *= (1.0 - a)[..., None]
    premul += np.asarray(colour, dtype=np.float64) * a[..., None]
    alpha *= 1.0 - a
    alpha += a


def _block_mean(x: np.ndarray, k: int) -> np.ndarray:
    h, w = x.shape[:2]
    return x.reshape(h // k, k, w // k, k, *x.shape[2:]).mean(axis=(1, 3))


@functools.lru_cache(maxsize=4)
def _font(px: int):
    from PIL import ImageFont

    try:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans-Bold.ttf"
        return ImageFont.truetype(str(path), px)
    except (ImportError, OSError):
        return ImageFont.load_default(size=px)


@functools.lru_cache(maxsize=512)
def _glyph(text: str, radius: float) -> np.ndarray:
    """Ink mask (float, 0..1) of a label at ``_PHASES``× resolution, sized to sit inside a disc."""
    from PIL import Image, ImageDraw

    def ink(px: int) -> np.ndarray:
        font = _font(px)
        img = Image.new("L", (px * (len(text) + 2), px * 2), 0)
        ImageDraw.Draw(img).text((px // 2, px // 4), text, fill=255, font=font)
        arr = np.asarray(img, dtype=np.float64) / 255.0
        rows, cols = np.nonzero(arr > 0)
        if not rows.size:
            return np.zeros((1, 1))
        return arr[rows.min(): rows.max() + 1, cols.min(): cols.max() + 1]

    k = _PHASES
    probe = ink(100)  # scale so that the digits are about one radius high and fit the disc
    px = 100.0 * k * radius * 1.0 / probe.shape[0]
    px = min(px, 100.0 * k * radius * 1.5 / probe.shape[1])
    return ink(max(4, int(round(px))))


class _Planes:
    """How a frame is stored: groups of planes ``(channels, size/k, size/k)`` uint8.

    ``rgb``: one group, R, G, B at full size. ``yuv`` (yuv420p, what ffmpeg reads): Y at full size,
    then U and V at half size; the bytes of the groups in order are one yuv420p frame.
    """

    def __init__(self, size: int, mode: str) -> None:
        if mode not in ("rgb", "yuv"):
            raise ValueError(f"mode must be 'rgb' or 'yuv', got {mode!r}")
        self.size, self.mode = size, mode
        self.scales = (1,) if mode == "rgb" else (1, 2)

    def convert(self, premul: np.ndarray, alpha: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Premultiplied RGB ``(h, w, 3)`` (0..255) and alpha → per group (premultiplied values (c, h/k, w/k), alpha)."""
        if self.mode == "rgb":
            return [(np.moveaxis(premul, -1, 0), alpha)]
        full = (premul @ _YUV.T) * _YUV_SCALE + alpha[..., None] * _YUV_OFFSET
        half = _block_mean(full[..., 1:], 2)
        return [(full[None, ..., 0], alpha), (np.moveaxis(half, -1, 0), _block_mean(alpha, 2))]

    def opaque(self, rgb: np.ndarray) -> list[np.ndarray]:
        """An opaque RGB image → uint8 plane groups."""
        groups = self.convert(rgb.astype(np.float64), np.ones(rgb.shape[:2]))
        return [np.ascontiguousarray(np.clip(np.rint(v), 0, 255).astype(np.uint8)) for v, _ in groups]

    def flat(self, colour: Sequence[int]) -> list[np.ndarray]:
        """A flat colour's value in every group, shaped (c, 1, 1)."""
        groups = self.convert(np.full((2, 2, 3), colour, dtype=np.float64), np.ones((2, 2)))
        return [v[:, :1, :1].astype(np.float32) for v, _ in groups]

    def sprite(self, premul: np.ndarray, alpha: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per group (inverse alpha × 256 (h, w), premultiplied values × 256 + rounding (c, h, w)), uint16, for ``_blit``."""
        out = []
        for value, a in self.convert(premul, alpha):
            inv = np.rint((1.0 - a) * 256.0)
            val = np.clip(np.rint(value * 256.0 + 128.0), 0, 65535 - 255 * inv)
            out.append((inv.astype(np.uint16), val.astype(np.uint16)))
        return out


def _blit(groups: list[np.ndarray], scales: Sequence[int], sprite: list[tuple[np.ndarray, np.ndarray]],
          x0: int, y0: int) -> None:
    """Composite a sprite (top-left at even pixel ``x0, y0``) onto the plane groups, clipped to the frame."""
    for plane, k, (inv, val) in zip(groups, scales, sprite, strict=True):
        h, w = inv.shape
        px, py = x0 // k, y0 // k
        ax, ay = max(0, -px), max(0, -py)
        bx, by = min(w, plane.shape[2] - px), min(h, plane.shape[1] - py)
        if ax >= bx or ay >= by:
            continue
        dst = plane[:, py + ay: py + by, px + ax: px + bx]
        dst[...] = ((dst * inv[ay:by, ax:bx] + val[:, ay:by, ax:bx]) >> 8).astype(np.uint8)


def _tint(groups: list[np.ndarray], scales: Sequence[int], alpha: np.ndarray, values: Sequence[np.ndarray],
          x0: int, y0: int) -> None:
    """Blend a flat colour with coverage ``alpha`` (even-sized, even ``x0, y0``, inside the frame) into the groups."""
    for plane, k, value in zip(groups, scales, values, strict=True):
        a = alpha if k == 1 else (alpha[::2, ::2] + alpha[1::2, ::2] + alpha[::2, 1::2] + alpha[1::2, 1::2]) * 0.25
        h, w = a.shape
        dst = plane[:, y0 // k: y0 // k + h, x0 // k: x0 // k + w]
        dst[...] = (dst + (value - dst) * a + 0.5).astype(np.uint8)


class _Scene:
    """Everything needed to draw one version of one episode, frame by frame."""

    def __init__(self, episodes: Episodes, index: int, version: str, spec: VideoSpec, mode: str) -> None:
        self.spec, self.version = spec, version
        self.planes_kind = _Planes(spec.size, mode)
        size = spec.size
        self.radius = agent_radius_px(episodes, size)
        self.pix = world_to_pixel(frame_positions(episodes.positions[index].astype(np.float64), spec.n_frames), size)
        self.labels = [str(int(v)) for v in episodes.labels[index]]
        n = episodes.n_agents
        self.is_leader = np.zeros(n, dtype=bool)
        if version == REVIEW:
            self.is_leader[int(episodes.leader[index])] = True
        # Display-slot order: a random permutation of the agents that does not depend on the leader.
        self.order = np.arange(n)
        self.background = self._background(episodes, index)
        self.frame_planes = [p.copy() for p in self.background]
        self._sprites: dict[tuple, list] = {}
        self.sprite_size = 2 * int(np.ceil(self.radius)) + 6
        self.trail_frames = max(2, int(round(TRAIL_SECONDS * spec.fps))) if version == REVIEW else 0
        self.trail_r = max(0.8, 0.3 * self.radius)
        self.placements = self._placements().tolist()  # plain ints: the per-frame loop stays in Python
        self._drifting()
        self.leader_flags = [bool(v) for v in self.is_leader]
        self.trail_colours = [self.planes_kind.flat(AGENT_COLOUR), self.planes_kind.flat(LEADER_COLOUR)]
        self.trail_span = 2 * int(np.ceil(self.trail_r)) + 2
        self.trail_grid = np.arange(self.trail_span)
        # Two dots per frame (positions and midpoints), so that fast agents leave a line, not beads.
        self.trail_pix = np.empty((2 * len(self.pix) - 1, n, 2))
        self.trail_pix[0::2] = self.pix
        self.trail_pix[1::2] = 0.5 * (self.pix[1:] + self.pix[:-1])
        age = np.arange(1, 2 * self.trail_frames + 1)  # in half frames
        self.trail_age = age
        self.trail_weight = np.repeat(0.55 * (1.0 - age / (2 * self.trail_frames + 1)), n)[:, None, None]
        self.trail_class = np.tile(self.is_leader.astype(np.int64), len(age))[:, None, None]

    # background ---------------------------------------------------------------------------------
    def _background(self, episodes: Episodes, index: int) -> list[np.ndarray]:
        spec, mode = self.spec, self.planes_kind.mode
        size = spec.size
        if self.version == QUESTION:
            return [p.copy() for p in _arena_planes(size, mode, spec.clutter, spec.clutter_seed)]
        # The review arena is the cached one with the goal drawn in: only the goal's box (on even
        # pixels, so that yuv's half-size planes see whole 2x2 blocks) is converted again, which
        # gives the same bytes as converting the whole image.
        planes = [p.copy() for p in _arena_planes(size, mode, spec.clutter, spec.clutter_seed)]
        gx, gy = world_to_pixel(episodes.goal[index].astype(np.float64), size)
        threshold = float(_config(episodes).get("success_threshold", 0.12)) * size / (2 * VIEW)
        x0, x1 = max(0, int(gx - threshold) - 2) & ~1, min(size, (int(gx + threshold) + 4) & ~1)
        y0, y1 = max(0, int(gy - threshold) - 2) & ~1, min(size, (int(gy + threshold) + 4) & ~1)
        if x0 < x1 and y0 < y1:
            region = _arena_rgb(size, spec.clutter, spec.clutter_seed)[y0:y1, x0:x1].copy()
            ys, xs = np.mgrid[y0:y1, x0:x1] + 0.5
            zone = _coverage(xs, ys, gx, gy, threshold)
            ring = zone - _coverage(xs, ys, gx, gy, threshold - max(1.0, size / 320.0))
            dot = _coverage(xs, ys, gx, gy, max(1.5, 0.4 * self.radius))
            for colour, a in ((GOAL_COLOUR, 0.18 * zone), (GOAL_COLOUR, 0.85 * ring), ((20, 95, 40), dot)):
                region += (np.asarray(colour, dtype=np.float64) - region) * a[..., None]
            for plane, part, k in zip(planes, self.planes_kind.opaque(region), self.planes_kind.scales, strict=True):
                plane[:, y0 // k: y1 // k, x0 // k: x1 // k] = part
        return planes

    # agents -------------------------------------------------------------------------------------
    def _sprite(self, label: str, leader: bool, qx: int, qy: int) -> list:
        key = (label, leader, qx, qy)
        if key not in self._sprites:
            self._sprites[key] = _agent_sprite(self.planes_kind, self.sprite_size, self.radius, label, leader, qx, qy)
        return self._sprites[key]

    def _placements(self) -> np.ndarray:
        return _placements(self.pix, self.sprite_size)

    # distractors --------------------------------------------------------------------------------
    def _drifting(self) -> None:
        """The drifting distractors' placements and sizes; their sprites are made on first use."""
        spec = self.spec
        _, _, shapes, xy = clutter_layout(spec.clutter, spec.clutter_seed, spec.n_frames, float(spec.seconds))
        self.drift_shapes = shapes
        self.drift_sizes = [2 * int(np.ceil(_shape_extent(sh) * spec.size / (2.0 * VIEW))) + 6 for sh in shapes]
        pix = world_to_pixel(xy, spec.size)  # (F, k, 2)
        self.drift_placements = [_placements(pix[:, k], p, _CLUTTER_PHASES).tolist()
                                 for k, p in enumerate(self.drift_sizes)]
        self._drift_sprites: dict[tuple[int, int, int], list] = {}

    def _draw_drifting(self, f: int) -> None:
        for k, placements in enumerate(self.drift_placements):
            x0, y0, qx, qy = placements[f]
            key = (k, qx, qy)
            sprite = self._drift_sprites.get(key)
            if sprite is None:
                sprite = self._drift_sprites[key] = _shape_sprite(
                    self.planes_kind, self.drift_sizes[k], self.drift_shapes[k], qx, qy)
            _blit(self.frame_planes, self.planes_kind.scales, sprite, x0, y0)

    def _trails(self, f: int) -> None:
        """Fading dots at the agents' positions over the last ``trail_frames`` frames, under the discs."""
        k = self.trail_frames
        if not k or f == 0:
            return
        r, span, size = self.trail_r, self.trail_span, self.spec.size
        pts = self.trail_pix[np.maximum(2 * f - self.trail_age, 0)].reshape(-1, 2)  # (2k·n, 2)
        corner = np.floor(pts - (r + 0.5)).astype(np.int64)  # (M, 2) top-left of each dot's box
        lo, hi = corner.min(axis=0), corner.max(axis=0) + span
        bx0, by0 = max(0, int(lo[0])) & ~1, max(0, int(lo[1])) & ~1
        bx1, by1 = (min(size, int(hi[0]) + 1) + 1) & ~1, (min(size, int(hi[1]) + 1) + 1) & ~1
        if bx1 <= bx0 or by1 <= by0:
            return
        bw, bh = bx1 - bx0, by1 - by0
        gx = corner[:, :1] + self.trail_grid  # (M, span)
        gy = corner[:, 1:] + self.trail_grid
        dx = gx + 0.5 - pts[:, :1]
        dy = gy + 0.5 - pts[:, 1:]
        cov = np.clip(r + 0.5 - np.sqrt(dx[:, None, :] ** 2 + dy[:, :, None] ** 2), 0.0, 1.0)
        cov *= self.trail_weight
        flat = self.trail_class * (bh * bw) + (gy - by0)[:, :, None] * bw + (gx - bx0)[:, None, :]
        if lo[0] < bx0 or lo[1] < by0 or hi[0] > bx1 or hi[1] > by1:  # clipped at the frame's edge
            valid = ((gy >= by0) & (gy < by1))[:, :, None] & ((gx >= bx0) & (gx < bx1))[:, None, :]
            flat, cov = flat[valid], cov[valid]
        buf = np.zeros(2 * bh * bw)
        np.maximum.at(buf, flat.ravel(), cov.ravel())
        buf = buf.reshape(2, bh, bw).astype(np.float32)
        for c in (0, 1):
            _tint(self.frame_planes, self.planes_kind.scales, buf[c], self.trail_colours[c], bx0, by0)

    def frame(self, f: int) -> list[np.ndarray]:
        """Draw frame ``f`` into the scene's planes (overwritten by the next call) and return them."""
        for dst, src in zip(self.frame_planes, self.background, strict=True):
            np.copyto(dst, src)
        self._draw_drifting(f)  # under the trails and the agents: an agent always hides a distractor
        self._trails(f)
        for slot in self.order:
            x0, y0, qx, qy = self.placements[f][slot]
            sprite = self._sprite(self.labels[slot], self.leader_flags[slot], qx, qy)
            _blit(self.frame_planes, self.planes_kind.scales, sprite, x0, y0)
        return self.frame_planes


def _placements(pix: np.ndarray, sprite_size: int, phases: int = _PHASES) -> np.ndarray:
    """(..., 4) ints: even top-left corner (x0, y0) and 1/``phases``-pixel phase (qx, qy) that put a
    ``sprite_size`` sprite's centre on each point of ``pix`` (the phase picks the pre-shifted sprite)."""
    u = pix - (sprite_size / 2 - 1)
    origin = 2 * np.floor(u / 2).astype(np.int64)
    q = np.rint((u - origin) * phases).astype(np.int64)
    wrap = q >= 2 * phases
    q[wrap] -= 2 * phases
    origin[wrap] += 2
    return np.concatenate([origin, q], axis=-1)


@dataclass(frozen=True)
class _Shape:
    """A distractor, in world units: a ``bar`` (half-length ``a``, half-width ``b``), a ``square``
    (half-side ``a``) or a ``ring`` (outer radius ``a``, line width ``b``), turned by ``angle``."""

    kind: str
    a: float
    b: float
    angle: float
    colour: tuple[int, int, int]


def _shape_extent(shape: _Shape) -> float:
    return shape.a if shape.kind == "ring" else float(np.hypot(shape.a, shape.b))


def _random_shape(rng: np.random.Generator, drifting: bool) -> _Shape:
    # Sizes stay far from an agent's (a disc of radius 0.05): bars and squares much thinner or
    # smaller, rings hollow and 2.4-3.6 times as wide. Drifting shapes are short bars and squares
    # only: their sprites are redrawn every frame, and small ones keep that cheap.
    kind = ("bar", "square")[int(rng.integers(2))] if drifting else ("bar", "square", "ring")[int(rng.integers(3))]
    colour = CLUTTER_COLOURS[int(rng.integers(len(CLUTTER_COLOURS)))]
    angle = float(rng.uniform(0.0, np.pi))
    if kind == "bar":
        length = rng.uniform(0.04, 0.07) if drifting else rng.uniform(0.07, 0.15)
        return _Shape(kind, float(length), float(rng.uniform(0.008, 0.014)), angle, colour)
    if kind == "square":
        half = float(rng.uniform(0.01, 0.018))
        return _Shape(kind, half, half, angle, colour)
    return _Shape(kind, float(rng.uniform(0.12, 0.18)), 0.012, angle, colour)


def _reflect(x: np.ndarray) -> np.ndarray:
    """Fold positions into [-1, 1] as if bouncing off the walls."""
    y = np.mod(x + 1.0, 4.0)
    return np.where(y > 2.0, 4.0 - y, y) - 1.0


@functools.lru_cache(maxsize=64)
def clutter_layout(level: str, seed: int, n_frames: int, seconds: float):
    """``(static shapes, their centres (m, 2), drifting shapes, their centres (n_frames, k, 2))`` in
    world units: the distractors of one clip, from ``seed`` alone (the same for both versions)."""
    if level not in CLUTTER_LEVELS:
        raise ValueError(f"clutter must be one of {', '.join(CLUTTER_LEVELS)}, got {level!r}")
    n_static, n_drift = _CLUTTER_COUNTS[level]
    rng = np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=(CLUTTER_LEVELS.index(level),)))
    static = tuple(_random_shape(rng, False) for _ in range(n_static))
    static_xy = rng.uniform(-0.95, 0.95, size=(n_static, 2))
    drift = tuple(_random_shape(rng, True) for _ in range(n_drift))
    start = rng.uniform(-0.95, 0.95, size=(n_drift, 2))
    heading = rng.uniform(0.0, 2 * np.pi, size=n_drift)
    speed = rng.uniform(0.05, 0.2, size=n_drift)  # world units per second: slow beside the agents
    velocity = np.stack([np.cos(heading), np.sin(heading)], axis=-1) * speed[:, None]
    t = np.linspace(0.0, seconds, n_frames)[:, None, None]
    drift_xy = _reflect(start[None] + velocity[None] * t)
    for array in (static_xy, drift_xy):
        array.flags.writeable = False
    return static, static_xy, drift, drift_xy


def _shape_coverage(xs: np.ndarray, ys: np.ndarray, cx: float, cy: float, shape: _Shape, scale: float) -> np.ndarray:
    """Antialiased coverage of a distractor centred at pixel ``(cx, cy)``; ``scale`` pixels per world unit."""
    dx, dy = xs - cx, ys - cy
    a, b = shape.a * scale, shape.b * scale
    if shape.kind == "ring":
        d = np.sqrt(dx * dx + dy * dy)
        return np.clip(a + 0.5 - d, 0.0, 1.0) - np.clip(a - b + 0.5 - d, 0.0, 1.0)
    c, s = np.cos(shape.angle), np.sin(shape.angle)
    u, v = dx * c + dy * s, dy * c - dx * s
    return np.clip(a + 0.5 - np.abs(u), 0.0, 1.0) * np.clip(b + 0.5 - np.abs(v), 0.0, 1.0)


def _shape_sprite(planes: _Planes, p: int, shape: _Shape, qx: int, qy: int) -> list:
    """A drifting distractor as a blit sprite, centred at (p/2 - 1 + q/_CLUTTER_PHASES)."""
    cx, cy = p / 2 - 1 + qx / _CLUTTER_PHASES, p / 2 - 1 + qy / _CLUTTER_PHASES
    ys, xs = np.mgrid[0:p, 0:p] + 0.5
    premul, alpha = np.zeros((p, p, 3)), np.zeros((p, p))
    _over(premul, alpha, shape.colour, _CLUTTER_OPACITY * _shape_coverage(xs, ys, cx, cy, shape, planes.size / (2.0 * VIEW)))
    return planes.sprite(premul, alpha)


@functools.lru_cache(maxsize=8)
def _arena_rgb(size: int, clutter: str = "none", clutter_seed: int = 0) -> np.ndarray:
    """The arena with the static distractors of ``clutter`` baked in (none: the empty arena)."""
    if clutter == "none":
        return _empty_arena_rgb(size)
    img = _empty_arena_rgb(size).copy()
    shapes, centres, _, _ = clutter_layout(clutter, clutter_seed, 2, 1.0)
    scale = size / (2.0 * VIEW)
    for shape, (cx, cy) in zip(shapes, world_to_pixel(centres, size), strict=True):
        reach = _shape_extent(shape) * scale + 2
        x0, x1 = max(0, int(cx - reach)), min(size, int(cx + reach) + 1)
        y0, y1 = max(0, int(cy - reach)), min(size, int(cy + reach) + 1)
        if x0 >= x1 or y0 >= y1:
            continue
        ys, xs = np.mgrid[y0:y1, x0:x1] + 0.5
        a = _CLUTTER_OPACITY * _shape_coverage(xs, ys, cx, cy, shape, scale)
        region = img[y0:y1, x0:x1]
        region += (np.asarray(shape.colour, dtype=np.float64) - region) * a[..., None]
    img.flags.writeable = False
    return img


@functools.lru_cache(maxsize=8)
def _empty_arena_rgb(size: int) -> np.ndarray:
    """The empty arena: a light square inside the walls at ±1, a darker margin outside."""
    img = np.empty((size, size, 3))
    img[...] = OUTSIDE
    lo, hi = world_to_pixel(np.array([[-1.0, 1.0], [1.0, -1.0]]), size)
    lw = max(1.0, size / 320.0)
    c = np.arange(size) + 0.5
    inside_x = np.clip(np.minimum(c - lo[0], hi[0] - c) + 0.5, 0, 1)
    inside_y = np.clip(np.minimum(c - lo[1], hi[1] - c) + 0.5, 0, 1)
    ring_x = np.clip(np.minimum(c - lo[0] + lw, hi[0] + lw - c) + 0.5, 0, 1)
    ring_y = np.clip(np.minimum(c - lo[1] + lw, hi[1] + lw - c) + 0.5, 0, 1)
    img += (np.asarray(WALL_COLOUR) - img) * (ring_y[:, None] * ring_x[None, :])[..., None]
    img += (np.asarray(BACKGROUND) - img) * (inside_y[:, None] * inside_x[None, :])[..., None]
    img.flags.writeable = False
    return img


@functools.lru_cache(maxsize=8)
def _arena_planes(size: int, mode: str, clutter: str = "none", clutter_seed: int = 0) -> list[np.ndarray]:
    return _Planes(size, mode).opaque(_arena_rgb(size, clutter, clutter_seed))


@functools.lru_cache(maxsize=4096)
def _agent_sprite_cached(mode: str, size: int, p: int, radius: float, label: str, leader: bool, qx: int, qy: int):
    return _agent_sprite_build(_Planes(size, mode), p, radius, label, leader, qx, qy)


def _agent_sprite(planes: _Planes, p: int, radius: float, label: str, leader: bool, qx: int, qy: int) -> list:
    return _agent_sprite_cached(planes.mode, planes.size, p, radius, label, leader, qx, qy)


def _agent_sprite_build(planes: _Planes, p: int, radius: float, label: str, leader: bool, qx: int, qy: int) -> list:
    """Disc with a darker edge and the label in white, centred at (p/2 - 1 + q/4) in a p×p sprite."""
    cx, cy = p / 2 - 1 + qx / _PHASES, p / 2 - 1 + qy / _PHASES
    ys, xs = np.mgrid[0:p, 0:p] + 0.5
    edge_w = max(1.0, 0.12 * radius)
    premul, alpha = np.zeros((p, p, 3)), np.zeros((p, p))
    fill, edge = (LEADER_COLOUR, LEADER_EDGE) if leader else (AGENT_COLOUR, AGENT_EDGE)
    _over(premul, alpha, edge, _coverage(xs, ys, cx, cy, radius))
    _over(premul, alpha, fill, _coverage(xs, ys, cx, cy, radius - edge_w))
    if radius >= 3.0:  # below that a number is a smudge
        k = _PHASES
        ink = _glyph(label, radius)
        big = np.zeros((p * k, p * k))
        gh, gw = ink.shape
        top, left = int(round(cy * k - gh / 2)), int(round(cx * k - gw / 2))
        big[max(top, 0): top + gh, max(left, 0): left + gw] = ink[max(-top, 0): p * k - top, max(-left, 0): p * k - left]
        _over(premul, alpha, TEXT_COLOUR, _block_mean(big, k))
    return planes.sprite(premul, alpha)


def _scene_frames(episodes: Episodes, index: int, version: str, spec: VideoSpec, mode: str,
                  frames: Sequence[int] | None = None) -> Iterator[list[np.ndarray]]:
    scene = _Scene(episodes, _check_index(episodes, index), _check_version(version), spec, mode)
    for f in range(spec.n_frames) if frames is None else frames:
        if not 0 <= f < spec.n_frames:
            raise ValueError(f"frame index must be in 0..{spec.n_frames - 1}, got {f}")
        yield scene.frame(int(f))


def render_frames(episodes: Episodes, index: int, version: str = QUESTION, spec: VideoSpec | None = None,
                  frames: Sequence[int] | None = None) -> np.ndarray:
    """RGB frames ``(F, size, size, 3)`` uint8 of one version of an episode (all frames, or the listed ones)."""
    spec = spec or VideoSpec()
    # The scene draws every frame into the same buffers: copy each one out.
    return np.stack([np.moveaxis(g[0], 0, -1).copy() for g in _scene_frames(episodes, index, version, spec, "rgb", frames)])


# ---------------------------------------------------------------------------------------- encoding

def _ffmpeg_exe() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def _codec_args(fmt: str, spec: VideoSpec) -> list[str]:
    # Speed settings: a plain background and a few flat discs compress easily, so the fastest modes
    # keep them clean at a fraction of the default encoding time; constant quality (crf) rather than
    # a bitrate, so any size gets the same look. x264 ultrafast at crf 32 without lookahead gives the
    # same PSNR as superfast at crf 28 (about 49.5 dB at 480 px) for ~25 % less encoding CPU, in
    # files about twice as large (~140 kB per 5-s clip): the first start of a fresh clone renders
    # 424 of them, and encoding is most of its work.
    if fmt == "webm":
        return ["-c:v", "libvpx-vp9", "-deadline", "realtime", "-cpu-used", "8", "-lag-in-frames", "0",
                "-crf", "38", "-b:v", "0", "-row-mt", "0", "-threads", "1", "-f", "webm"]
    if fmt == "mp4":
        return ["-c:v", "libx264", "-preset", "ultrafast", "-crf", "32", "-threads", "1",
                "-x264-params", "rc-lookahead=0:sync-lookahead=0:bframes=0:mbtree=0",
                "-movflags", "+faststart", "-f", "mp4"]
    raise ValueError(f"video format must be one of {', '.join(FORMATS)}, got {fmt!r}")


def write_video(episodes: Episodes, index: int, version: str, outputs: Mapping[str, str | Path],
                spec: VideoSpec | None = None) -> dict[str, Path]:
    """Encode one version of an episode to every format in ``outputs`` (``{"webm": path, "mp4": path}``).

    Frames are rendered once and piped to one ffmpeg process. Each file is written under a
    temporary name and renamed when complete, so a crash never leaves a half file under the real name.
    """
    spec = spec or VideoSpec()
    if not outputs:
        raise ValueError("no outputs given; pass e.g. {'webm': 'a.webm', 'mp4': 'a.mp4'}")
    final = {fmt: Path(path) for fmt, path in outputs.items()}
    tmp = {fmt: path.with_name(f".{path.name}.part") for fmt, path in final.items()}
    cmd = [_ffmpeg_exe(), "-nostdin", "-hide_banner", "-loglevel", "error", "-y",
           "-f", "rawvideo", "-pix_fmt", "yuv420p", "-s", f"{spec.size}x{spec.size}",
           "-framerate", str(spec.fps), "-i", "pipe:0"]
    for fmt, path in tmp.items():
        codec = _codec_args(fmt, spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        cmd += ["-map", "0:v", "-an", "-sn", "-dn", "-map_metadata", "-1", "-map_chapters", "-1",
                "-pix_fmt", "yuv420p", *_COLOUR_TAGS, "-fflags", "+bitexact", "-flags:v", "+bitexact",
                *codec, str(path)]
    frames = _scene_frames(episodes, index, version, spec, "yuv")
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
        try:
            try:
                for planes in frames:
                    for plane in planes:
                        proc.stdin.write(plane.data)
            finally:
                proc.stdin.close()
        except BrokenPipeError:
            pass
        except BaseException:
            proc.kill()
            proc.wait()
            _remove(tmp.values())
            raise
        rc = proc.wait()
        if rc != 0:
            err.seek(0)
            message = err.read().decode(errors="replace").strip()[-2000:]
            _remove(tmp.values())
            raise RuntimeError(f"ffmpeg failed (exit {rc}) writing {', '.join(map(str, final.values()))}: {message}")
    for fmt, path in tmp.items():
        os.replace(path, final[fmt])
    return final


def _remove(paths) -> None:
    for path in paths:
        Path(path).unlink(missing_ok=True)


def write_poster(episodes: Episodes, index: int, path: str | Path, spec: VideoSpec | None = None) -> Path:
    """PNG of the question video's first frame (no text chunks), written atomically."""
    from PIL import Image

    spec = spec or VideoSpec()
    frame = render_frames(episodes, index, QUESTION, spec, frames=[0])[0]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part")
    Image.fromarray(frame).save(tmp, format="PNG")
    os.replace(tmp, path)
    return path


def probe_metadata(path: str | Path) -> list[tuple[str, str]]:
    """Every metadata tag (container and streams) that ffmpeg reads from a media file, as (key, value)."""
    proc = subprocess.run([_ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path)],
                          capture_output=True, text=True, errors="replace")
    tags, in_block, indent = [], False, 0
    for line in proc.stderr.splitlines():
        stripped = line.strip()
        if stripped == "Metadata:":
            in_block, indent = True, len(line) - len(line.lstrip())
            continue
        if in_block:
            if len(line) - len(line.lstrip()) > indent and ":" in stripped:
                key, _, value = stripped.partition(":")
                tags.append((key.strip(), value.strip()))
                continue
            in_block = False
    return tags


# ---------------------------------------------------------------------------------------- pictures

def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=120)
    FigureCanvasAgg(fig)
    return fig


def _arena(ax, episodes: Episodes, index: int) -> None:
    from matplotlib.patches import Circle, Rectangle

    ax.add_patch(Rectangle((-1, -1), 2, 2, fill=False, edgecolor=np.asarray(WALL_COLOUR) / 255, lw=1))
    gx, gy = episodes.goal[index]
    threshold = float(_config(episodes).get("success_threshold", 0.12))
    ax.add_patch(Circle((gx, gy), threshold, color=np.asarray(GOAL_COLOUR) / 255, alpha=0.2, lw=0))
    ax.plot([gx], [gy], marker="*", ms=12, color=np.asarray(GOAL_COLOUR) / 255, zorder=5)
    ax.set_xlim(-VIEW, VIEW)
    ax.set_ylim(-VIEW, VIEW)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _agents_at(ax, episodes: Episodes, index: int, xy: np.ndarray, *, numbers: bool = True) -> None:
    from matplotlib.patches import Circle

    radius = float(_config(episodes).get("physics", {}).get("radius", 0.05))
    leader = int(episodes.leader[index])
    for slot in range(episodes.n_agents):
        colour = LEADER_COLOUR if slot == leader else AGENT_COLOUR
        edge = LEADER_EDGE if slot == leader else AGENT_EDGE
        ax.add_patch(Circle(tuple(xy[slot]), radius, facecolor=np.asarray(colour) / 255,
                            edgecolor=np.asarray(edge) / 255, lw=0.8, zorder=10 + slot))
        if numbers:
            ax.text(*xy[slot], str(int(episodes.labels[index, slot])), ha="center", va="center",
                    fontsize=6, color="white", fontweight="bold", zorder=30)


def _title(episodes: Episodes, index: int) -> str:
    ok = "reached the goal" if bool(episodes.success()[index]) else "did not reach the goal"
    return (f"{episodes.controller}, episode {index}: leader is number {int(episodes.leader_label()[index])}, "
            f"team {ok}")


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def plot_paths(episodes: Episodes, index: int, path: str | Path) -> Path:
    """PNG of every agent's path over the episode; the leader's path in the leader colour, thicker."""
    index = _check_index(episodes, index)
    fig = _figure(5.2, 5.6)
    ax = fig.add_subplot(1, 1, 1)
    _arena(ax, episodes, index)
    pos = episodes.positions[index]
    leader = int(episodes.leader[index])
    for slot in range(episodes.n_agents):
        is_leader = slot == leader
        colour = np.asarray(LEADER_COLOUR if is_leader else AGENT_COLOUR) / 255
        ax.plot(pos[:, slot, 0], pos[:, slot, 1], color=colour, lw=2.0 if is_leader else 1.0,
                alpha=0.95 if is_leader else 0.6, zorder=8 if is_leader else 6,
                label="leader" if is_leader else ("followers" if slot == (1 if leader == 0 else 0) else None))
        ax.plot([pos[0, slot, 0]], [pos[0, slot, 1]], marker="o", ms=3, mfc="none", color=colour, zorder=7)
    _agents_at(ax, episodes, index, pos[-1])
    ax.legend(loc="lower right", fontsize=7, frameon=False)
    ax.set_title(_title(episodes, index), fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def snapshot_strip(episodes: Episodes, index: int, path: str | Path,
                   times: Sequence[float] | None = None) -> Path:
    """PNG of the team at several times (seconds of the episode), with trails so far; leader marked."""
    index = _check_index(episodes, index)
    dt = float(_config(episodes).get("physics", {}).get("dt", 0.1))
    end = episodes.steps * dt
    times = list(np.linspace(0.0, end, 5)) if times is None else [float(t) for t in times]
    if not times or any(not 0.0 <= t <= end + 1e-9 for t in times):
        raise ValueError(f"times must be a non-empty list of seconds in [0, {end:g}] (the episode's length), got {times}")
    pos = episodes.positions[index].astype(np.float64)
    fine = frame_positions(pos, episodes.steps * 10 + 1)  # 10 samples per step for smooth trails
    leader = int(episodes.leader[index])
    fig = _figure(2.3 * len(times), 2.8)
    for k, t in enumerate(times):
        ax = fig.add_subplot(1, len(times), k + 1)
        _arena(ax, episodes, index)
        upto = int(round(t / end * (fine.shape[0] - 1)))
        for slot in range(episodes.n_agents):
            colour = np.asarray(LEADER_COLOUR if slot == leader else AGENT_COLOUR) / 255
            ax.plot(fine[: upto + 1, slot, 0], fine[: upto + 1, slot, 1], color=colour, lw=0.8, alpha=0.6)
        _agents_at(ax, episodes, index, fine[upto])
        ax.set_title(f"t = {t:.1f} s", fontsize=8)
    fig.suptitle(_title(episodes, index), fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------- quick look

def render_episode(episodes: Episodes, index: int, out_dir: str | Path, spec: VideoSpec | None = None,
                   formats: Sequence[str] = FORMATS, prefix: str = "episode") -> list[Path]:
    """Both versions in every format, the poster, the path plot and the snapshot strip of one episode.

    Descriptive names (``{prefix}{index}_question.mp4``...) for looking by hand; study sets use
    opaque names instead (``training.render.stimuli``).
    """
    spec = spec or VideoSpec()
    index = _check_index(episodes, index)
    for fmt in formats:
        _codec_args(fmt, spec)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{prefix}{index}"
    written: list[Path] = []
    for version in VERSIONS:
        written += write_video(episodes, index, version, {f: out / f"{stem}_{version}.{f}" for f in formats}, spec).values()
    written.append(write_poster(episodes, index, out / f"{stem}_poster.png", spec))
    written.append(plot_paths(episodes, index, out / f"{stem}_paths.png"))
    written.append(snapshot_strip(episodes, index, out / f"{stem}_snapshots.png"))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m training.render.draw", description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", help="episode file (.npz); default: roll out a random team")
    parser.add_argument("--index", type=int, default=0, help="episode to render (default 0)")
    parser.add_argument("--out", default="render-preview", help="output folder (default render-preview/)")
    parser.add_argument("--size", type=int, default=480, help="video size in pixels (default 480)")
    parser.add_argument("--seconds", type=float, default=5.0, help="clip length (default 5)")
    parser.add_argument("--fps", type=int, default=30, help="frames per second (default 30)")
    parser.add_argument("--n-agents", type=int, default=6, help="team size of the random rollout (default 6)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random rollout (default 0)")
    args = parser.parse_args(argv)
    try:
        spec = VideoSpec(args.size, args.fps, args.seconds)
        if args.episodes:
            from sim.episodes import load_episodes

            episodes = load_episodes(args.episodes)
        else:
            from sim.rollout import RandomController, rollout
            from sim.scenario import LeaderFollowerConfig

            cfg = LeaderFollowerConfig(n_agents=args.n_agents, goal_at_top=True)
            episodes = rollout(RandomController(), cfg, args.index + 1, args.seed)
        paths = render_episode(episodes, args.index, args.out, spec)
    except ValueError as exc:
        parser.exit(2, f"python -m training.render.draw: error: {exc}\n")
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
