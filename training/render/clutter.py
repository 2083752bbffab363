"""Distractor shapes (visual clutter): their kinds, sizes, colours and where they are in every frame.

Visual clutter (``VideoSpec(clutter="medium" | "high", clutter_seed=S)``) adds distractor shapes
to both versions, the same ones in each: thin bars, small squares and large rings in muted,
non-agent colours, some static (baked into the background once) and some drifting (a
premultiplied sprite per quarter-pixel phase, blitted under the agents like an agent's). Their
layout follows from ``clutter_seed`` alone, never from the leader or the goal; ``"none"`` (the
default) draws exactly what it drew before.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from training.render.clip import CLUTTER_LEVELS, VIEW
from training.render.raster import Planes, over

__all__ = ["CLUTTER_COLOURS", "CLUTTER_OPACITY", "CLUTTER_PHASES", "clutter_layout", "shape_extent",
           "shape_coverage", "shape_sprite"]

_CLUTTER_COUNTS = {"none": (0, 0), "medium": (7, 2), "high": (16, 4)}  # (static, drifting) shapes
# Muted greys, sage, sand and mauve: far from the agents' blue and the leader's orange.
CLUTTER_COLOURS = ((178, 178, 172), (168, 186, 166), (204, 190, 160), (196, 172, 186))
CLUTTER_OPACITY = 0.7
# Drifting distractors move on a whole-pixel grid (4 sprites each instead of an agent's 64): they
# are slow and faint, and building sub-pixel sprites for them cost more than the whole frame loop.
CLUTTER_PHASES = 1


@dataclass(frozen=True)
class _Shape:
    """A distractor, in world units: a ``bar`` (half-length ``a``, half-width ``b``), a ``square``
    (half-side ``a``) or a ``ring`` (outer radius ``a``, line width ``b``), turned by ``angle``."""

    kind: str
    a: float
    b: float
    angle: float
    colour: tuple[int, int, int]


def shape_extent(shape: _Shape) -> float:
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


def shape_coverage(xs: np.ndarray, ys: np.ndarray, cx: float, cy: float, shape: _Shape, scale: float) -> np.ndarray:
    """Antialiased coverage of a distractor centred at pixel ``(cx, cy)``; ``scale`` pixels per world unit."""
    dx, dy = xs - cx, ys - cy
    a, b = shape.a * scale, shape.b * scale
    if shape.kind == "ring":
        d = np.sqrt(dx * dx + dy * dy)
        return np.clip(a + 0.5 - d, 0.0, 1.0) - np.clip(a - b + 0.5 - d, 0.0, 1.0)
    c, s = np.cos(shape.angle), np.sin(shape.angle)
    u, v = dx * c + dy * s, dy * c - dx * s
    return np.clip(a + 0.5 - np.abs(u), 0.0, 1.0) * np.clip(b + 0.5 - np.abs(v), 0.0, 1.0)


def shape_sprite(planes: Planes, p: int, shape: _Shape, qx: int, qy: int) -> list:
    """A drifting distractor as a blit sprite, centred at (p/2 - 1 + q/CLUTTER_PHASES)."""
    cx, cy = p / 2 - 1 + qx / CLUTTER_PHASES, p / 2 - 1 + qy / CLUTTER_PHASES
    ys, xs = np.mgrid[0:p, 0:p] + 0.5
    premul, alpha = np.zeros((p, p, 3)), np.zeros((p, p))
    over(premul, alpha, shape.colour, CLUTTER_OPACITY * shape_coverage(xs, ys, cx, cy, shape, planes.size / (2.0 * VIEW)))
    return planes.sprite(premul, alpha)
