"""Pixel work: antialiased coverage, compositing, label glyphs, and frames stored as RGB or yuv420p planes.

Every agent is a premultiplied sprite (disc, edge, number) cached per label and quarter-pixel
phase, blitted onto a cached background; videos are rendered straight into yuv420p planes (BT.601).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["PHASES", "coverage", "over", "block_mean", "glyph", "Planes", "blit", "tint"]

PHASES = 4  # sprite positions are quantised to 1/4 pixel
_YUV = np.array([[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5], [0.5, -0.418688, -0.081312]])
_YUV_SCALE = np.array([219.0, 224.0, 224.0]) / 255.0
_YUV_OFFSET = np.array([16.0, 128.0, 128.0])


def coverage(xs: np.ndarray, ys: np.ndarray, cx: float, cy: float, r: float) -> np.ndarray:
    """Antialiased coverage of a disc on a grid of pixel-centre coordinates (1-pixel ramp)."""
    d = np.sqrt((xs - cx) ** 2 + (ys - cy) ** 2)
    return np.clip(r + 0.5 - d, 0.0, 1.0)


def over(premul: np.ndarray, alpha: np.ndarray, colour: Sequence[int], a: np.ndarray) -> None:
    """Composite a flat colour with coverage ``a`` over a premultiplied image, in place."""
    premul *= (1.0 - a)[..., None]
    premul += np.asarray(colour, dtype=np.float64) * a[..., None]
    alpha *= 1.0 - a
    alpha += a


def block_mean(x: np.ndarray, k: int) -> np.ndarray:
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
def glyph(text: str, radius: float) -> np.ndarray:
    """Ink mask (float, 0..1) of a label at ``PHASES``× resolution, sized to sit inside a disc."""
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

    k = PHASES
    probe = ink(100)  # scale so that the digits are about one radius high and fit the disc
    px = 100.0 * k * radius * 1.0 / probe.shape[0]
    px = min(px, 100.0 * k * radius * 1.5 / probe.shape[1])
    return ink(max(4, int(round(px))))


class Planes:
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
        half = block_mean(full[..., 1:], 2)
        return [(full[None, ..., 0], alpha), (np.moveaxis(half, -1, 0), block_mean(alpha, 2))]

    def opaque(self, rgb: np.ndarray) -> list[np.ndarray]:
        """An opaque RGB image → uint8 plane groups."""
        groups = self.convert(rgb.astype(np.float64), np.ones(rgb.shape[:2]))
        return [np.ascontiguousarray(np.clip(np.rint(v), 0, 255).astype(np.uint8)) for v, _ in groups]

    def flat(self, colour: Sequence[int]) -> list[np.ndarray]:
        """A flat colour's value in every group, shaped (c, 1, 1)."""
        groups = self.convert(np.full((2, 2, 3), colour, dtype=np.float64), np.ones((2, 2)))
        return [v[:, :1, :1].astype(np.float32) for v, _ in groups]

    def sprite(self, premul: np.ndarray, alpha: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per group (inverse alpha × 256 (h, w), premultiplied values × 256 + rounding (c, h, w)), uint16, for ``blit``."""
        out = []
        for value, a in self.convert(premul, alpha):
            inv = np.rint((1.0 - a) * 256.0)
            val = np.clip(np.rint(value * 256.0 + 128.0), 0, 65535 - 255 * inv)
            out.append((inv.astype(np.uint16), val.astype(np.uint16)))
        return out


def blit(groups: list[np.ndarray], scales: Sequence[int], sprite: list[tuple[np.ndarray, np.ndarray]],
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


def tint(groups: list[np.ndarray], scales: Sequence[int], alpha: np.ndarray, values: Sequence[np.ndarray],
          x0: int, y0: int) -> None:
    """Blend a flat colour with coverage ``alpha`` (even-sized, even ``x0, y0``, inside the frame) into the groups."""
    for plane, k, value in zip(groups, scales, values, strict=True):
        a = alpha if k == 1 else (alpha[::2, ::2] + alpha[1::2, ::2] + alpha[::2, 1::2] + alpha[1::2, 1::2]) * 0.25
        h, w = a.shape
        dst = plane[:, y0 // k: y0 // k + h, x0 // k: x0 // k + w]
        dst[...] = (dst + (value - dst) * a + 0.5).astype(np.uint8)
