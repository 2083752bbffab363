"""The arena's background: the walls and the floor, with the static distractors baked in."""

from __future__ import annotations

import functools

import numpy as np

from training.render.clip import BACKGROUND, OUTSIDE, VIEW, WALL_COLOUR, world_to_pixel
from training.render.clutter import CLUTTER_OPACITY, clutter_layout, shape_coverage, shape_extent
from training.render.raster import Planes

__all__ = ["arena_rgb", "arena_planes"]


@functools.lru_cache(maxsize=8)
def arena_rgb(size: int, clutter: str = "none", clutter_seed: int = 0) -> np.ndarray:
    """The arena with the static distractors of ``clutter`` baked in (none: the empty arena)."""
    if clutter == "none":
        return _empty_arena_rgb(size)
    img = _empty_arena_rgb(size).copy()
    shapes, centres, _, _ = clutter_layout(clutter, clutter_seed, 2, 1.0)
    scale = size / (2.0 * VIEW)
    for shape, (cx, cy) in zip(shapes, world_to_pixel(centres, size), strict=True):
        reach = shape_extent(shape) * scale + 2
        x0, x1 = max(0, int(cx - reach)), min(size, int(cx + reach) + 1)
        y0, y1 = max(0, int(cy - reach)), min(size, int(cy + reach) + 1)
        if x0 >= x1 or y0 >= y1:
            continue
        ys, xs = np.mgrid[y0:y1, x0:x1] + 0.5
        a = CLUTTER_OPACITY * shape_coverage(xs, ys, cx, cy, shape, scale)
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
def arena_planes(size: int, mode: str, clutter: str = "none", clutter_seed: int = 0) -> list[np.ndarray]:
    return Planes(size, mode).opaque(arena_rgb(size, clutter, clutter_seed))
