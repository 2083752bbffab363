"""Drawing an episode's frames: the scene (background, drifting distractors, trails, agent sprites).

Frames are rasterised with numpy: every agent is a premultiplied sprite (disc, edge, number)
cached per label and quarter-pixel phase, blitted onto a cached background.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Sequence

import numpy as np

from sim.episodes import Episodes
from training.render.arena import arena_planes, arena_rgb
from training.render.clip import (
    AGENT_COLOUR,
    AGENT_EDGE,
    GOAL_COLOUR,
    LEADER_COLOUR,
    LEADER_EDGE,
    QUESTION,
    REVIEW,
    TEXT_COLOUR,
    TRAIL_SECONDS,
    VIEW,
    VideoSpec,
    agent_radius_px,
    check_index,
    check_version,
    episode_config,
    frame_positions,
    world_to_pixel,
)
from training.render.clutter import CLUTTER_PHASES, clutter_layout, shape_extent, shape_sprite
from training.render.raster import PHASES, Planes, blit, block_mean, coverage, glyph, over, tint

__all__ = ["render_frames", "scene_frames"]


class _Scene:
    """Everything needed to draw one version of one episode, frame by frame."""

    def __init__(self, episodes: Episodes, index: int, version: str, spec: VideoSpec, mode: str) -> None:
        self.spec, self.version = spec, version
        self.planes_kind = Planes(spec.size, mode)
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
            return [p.copy() for p in arena_planes(size, mode, spec.clutter, spec.clutter_seed)]
        # The review arena is the cached one with the goal drawn in: only the goal's box (on even
        # pixels, so that yuv's half-size planes see whole 2x2 blocks) is converted again, which
        # gives the same bytes as converting the whole image.
        planes = [p.copy() for p in arena_planes(size, mode, spec.clutter, spec.clutter_seed)]
        gx, gy = world_to_pixel(episodes.goal[index].astype(np.float64), size)
        threshold = float(episode_config(episodes).get("success_threshold", 0.12)) * size / (2 * VIEW)
        x0, x1 = max(0, int(gx - threshold) - 2) & ~1, min(size, (int(gx + threshold) + 4) & ~1)
        y0, y1 = max(0, int(gy - threshold) - 2) & ~1, min(size, (int(gy + threshold) + 4) & ~1)
        if x0 < x1 and y0 < y1:
            region = arena_rgb(size, spec.clutter, spec.clutter_seed)[y0:y1, x0:x1].copy()
            ys, xs = np.mgrid[y0:y1, x0:x1] + 0.5
            zone = coverage(xs, ys, gx, gy, threshold)
            ring = zone - coverage(xs, ys, gx, gy, threshold - max(1.0, size / 320.0))
            dot = coverage(xs, ys, gx, gy, max(1.5, 0.4 * self.radius))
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
        self.drift_sizes = [2 * int(np.ceil(shape_extent(sh) * spec.size / (2.0 * VIEW))) + 6 for sh in shapes]
        pix = world_to_pixel(xy, spec.size)  # (F, k, 2)
        self.drift_placements = [_placements(pix[:, k], p, CLUTTER_PHASES).tolist()
                                 for k, p in enumerate(self.drift_sizes)]
        self._drift_sprites: dict[tuple[int, int, int], list] = {}

    def _draw_drifting(self, f: int) -> None:
        for k, placements in enumerate(self.drift_placements):
            x0, y0, qx, qy = placements[f]
            key = (k, qx, qy)
            sprite = self._drift_sprites.get(key)
            if sprite is None:
                sprite = self._drift_sprites[key] = shape_sprite(
                    self.planes_kind, self.drift_sizes[k], self.drift_shapes[k], qx, qy)
            blit(self.frame_planes, self.planes_kind.scales, sprite, x0, y0)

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
            tint(self.frame_planes, self.planes_kind.scales, buf[c], self.trail_colours[c], bx0, by0)

    def frame(self, f: int) -> list[np.ndarray]:
        """Draw frame ``f`` into the scene's planes (overwritten by the next call) and return them."""
        for dst, src in zip(self.frame_planes, self.background, strict=True):
            np.copyto(dst, src)
        self._draw_drifting(f)  # under the trails and the agents: an agent always hides a distractor
        self._trails(f)
        for slot in self.order:
            x0, y0, qx, qy = self.placements[f][slot]
            sprite = self._sprite(self.labels[slot], self.leader_flags[slot], qx, qy)
            blit(self.frame_planes, self.planes_kind.scales, sprite, x0, y0)
        return self.frame_planes


def _placements(pix: np.ndarray, sprite_size: int, phases: int = PHASES) -> np.ndarray:
    """(..., 4) ints: even top-left corner (x0, y0) and 1/``phases``-pixel phase (qx, qy) that put a
    ``sprite_size`` sprite's centre on each point of ``pix`` (the phase picks the pre-shifted sprite)."""
    u = pix - (sprite_size / 2 - 1)
    origin = 2 * np.floor(u / 2).astype(np.int64)
    q = np.rint((u - origin) * phases).astype(np.int64)
    wrap = q >= 2 * phases
    q[wrap] -= 2 * phases
    origin[wrap] += 2
    return np.concatenate([origin, q], axis=-1)


@functools.lru_cache(maxsize=4096)
def _agent_sprite_cached(mode: str, size: int, p: int, radius: float, label: str, leader: bool, qx: int, qy: int):
    return _agent_sprite_build(Planes(size, mode), p, radius, label, leader, qx, qy)


def _agent_sprite(planes: Planes, p: int, radius: float, label: str, leader: bool, qx: int, qy: int) -> list:
    return _agent_sprite_cached(planes.mode, planes.size, p, radius, label, leader, qx, qy)


def _agent_sprite_build(planes: Planes, p: int, radius: float, label: str, leader: bool, qx: int, qy: int) -> list:
    """Disc with a darker edge and the label in white, centred at (p/2 - 1 + q/4) in a p×p sprite."""
    cx, cy = p / 2 - 1 + qx / PHASES, p / 2 - 1 + qy / PHASES
    ys, xs = np.mgrid[0:p, 0:p] + 0.5
    edge_w = max(1.0, 0.12 * radius)
    premul, alpha = np.zeros((p, p, 3)), np.zeros((p, p))
    fill, edge = (LEADER_COLOUR, LEADER_EDGE) if leader else (AGENT_COLOUR, AGENT_EDGE)
    over(premul, alpha, edge, coverage(xs, ys, cx, cy, radius))
    over(premul, alpha, fill, coverage(xs, ys, cx, cy, radius - edge_w))
    if radius >= 3.0:  # below that a number is a smudge
        k = PHASES
        ink = glyph(label, radius)
        big = np.zeros((p * k, p * k))
        gh, gw = ink.shape
        top, left = int(round(cy * k - gh / 2)), int(round(cx * k - gw / 2))
        big[max(top, 0): top + gh, max(left, 0): left + gw] = ink[max(-top, 0): p * k - top, max(-left, 0): p * k - left]
        over(premul, alpha, TEXT_COLOUR, block_mean(big, k))
    return planes.sprite(premul, alpha)


def scene_frames(episodes: Episodes, index: int, version: str, spec: VideoSpec, mode: str,
                  frames: Sequence[int] | None = None) -> Iterator[list[np.ndarray]]:
    scene = _Scene(episodes, check_index(episodes, index), check_version(version), spec, mode)
    for f in range(spec.n_frames) if frames is None else frames:
        if not 0 <= f < spec.n_frames:
            raise ValueError(f"frame index must be in 0..{spec.n_frames - 1}, got {f}")
        yield scene.frame(int(f))


def render_frames(episodes: Episodes, index: int, version: str = QUESTION, spec: VideoSpec | None = None,
                  frames: Sequence[int] | None = None) -> np.ndarray:
    """RGB frames ``(F, size, size, 3)`` uint8 of one version of an episode (all frames, or the listed ones)."""
    spec = spec or VideoSpec()
    # The scene draws every frame into the same buffers: copy each one out.
    return np.stack([np.moveaxis(g[0], 0, -1).copy() for g in scene_frames(episodes, index, version, spec, "rgb", frames)])
