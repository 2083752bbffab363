"""Catch videos padded to the sizes of the scored ones, so the network panel cannot tell them apart.

In a catch video only the leader moves, so it compresses to about half the size of a scored video
of the same condition: anyone who opens the browser's network panel could tell the attention
checks by their size. Each catch question MP4 gets a top-level ``free`` box (ISO/IEC 14496-12
§8.1.2: its contents are ignored by every player) that brings it to a size drawn, from the seed,
among the scored question videos' sizes of its condition. The padding goes after the last box, so
no offset inside the file moves; a file padded before has its trailing ``free`` box replaced, so a
resumed build pads to the same size again and files stay byte-identical for a seed.

A plain set mixes the same catch stimuli into every algorithm's trials: their target is drawn
among the scored sizes that lie within every algorithm's range (all of them if those ranges do not
overlap). A WebM catch file gets an EBML ``Void`` element (ID 0xEC, which every Matroska reader
skips) as the last child of its Segment, whose size is rewritten in place; the same replacement
of a trailing one makes it idempotent.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

__all__ = ["FREE", "mp4_boxes", "pad_catch_videos", "pad_mp4", "pad_webm", "padding_target",
           "webm_segment"]

FREE = b"free"
_PAD_DOMAIN = 9  # beside the domains of training.render.stimulus_task


def mp4_boxes(data: bytes) -> list[tuple[bytes, int, int]]:
    """(type, offset, size) of every top-level box; a ValueError if ``data`` is not an MP4."""
    boxes, at = [], 0
    while at < len(data):
        if at + 8 > len(data):
            raise ValueError(f"truncated MP4 box header at byte {at}")
        size, kind = struct.unpack(">I4s", data[at:at + 8])
        if size == 1:
            if at + 16 > len(data):
                raise ValueError(f"truncated MP4 box header at byte {at}")
            size = struct.unpack(">Q", data[at + 8:at + 16])[0]
        elif size == 0:
            size = len(data) - at
        if size < 8 or at + size > len(data):
            raise ValueError(f"MP4 box {kind!r} at byte {at} has a bad size {size}")
        boxes.append((kind, at, size))
        at += size
    if not boxes or boxes[0][0] != b"ftyp":
        raise ValueError("not an MP4 file (it does not start with an ftyp box)")
    return boxes


def pad_mp4(path: Path, size: int) -> int:
    """Pad the MP4 at ``path`` to ``size`` bytes with a trailing ``free`` box (replacing one that
    ends it already); returns the new size. A file that is already within 8 bytes of ``size`` or
    larger keeps its unpadded size (a box needs 8 bytes of header)."""
    data = path.read_bytes()
    boxes = mp4_boxes(data)
    kind, offset, _ = boxes[-1]
    if kind == FREE and len(boxes) > 1:
        data = data[:offset]
    gap = size - len(data)
    if gap >= 8:
        data += struct.pack(">I4s", gap, FREE) + bytes(gap - 8)
    part = path.with_name(f".{path.name}.pad")
    part.write_bytes(data)
    part.replace(path)
    return len(data)


def _vint(data: bytes, at: int, keep_marker: bool) -> tuple[int, int]:
    """(value, length) of the EBML variable-size integer at ``at`` (an element ID keeps its marker
    bit; a size does not)."""
    if at >= len(data) or data[at] == 0:
        raise ValueError(f"not a WebM file (bad EBML number at byte {at})")
    first, length, mask = data[at], 1, 0x80
    while not first & mask:
        mask >>= 1
        length += 1
    value = first if keep_marker else first & (mask - 1)
    for byte in data[at + 1:at + length]:
        value = (value << 8) | byte
    return value, length


VOID, SEGMENT, EBML = 0xEC, 0x18538067, 0x1A45DFA3


def webm_segment(data: bytes) -> tuple[int, int, int, int | None]:
    """(offset of the Segment's size field, its length, where the Segment's data starts, the
    offset of a Void that ends it or None); a ValueError if ``data`` is not such a WebM file."""
    ident, n = _vint(data, 0, True)
    if ident != EBML:
        raise ValueError("not a WebM file (it does not start with an EBML header)")
    size, m = _vint(data, n, False)
    at = n + m + size
    ident, n = _vint(data, at, True)
    if ident != SEGMENT:
        raise ValueError("not a WebM file (no Segment after the EBML header)")
    size_at = at + n
    size, length = _vint(data, size_at, False)
    start = size_at + length
    if size != (1 << (7 * length)) - 1 and start + size != len(data):
        raise ValueError("the WebM Segment does not end the file; it cannot be padded")
    last, child = None, start
    while child < len(data):
        ident, n = _vint(data, child, True)
        size, m = _vint(data, child + n, False)
        last = child if ident == VOID else None
        child += n + m + size
    return size_at, length, start, last


def pad_webm(path: Path, size: int) -> int:
    """Pad the WebM at ``path`` to ``size`` bytes with a trailing Void element (replacing one that
    ends it already); returns the new size (unchanged below 9 bytes of room)."""
    data = path.read_bytes()
    size_at, length, start, last = webm_segment(data)
    if last is not None:
        data = data[:last]
    gap = size - len(data)
    if gap >= 9:
        data += bytes([VOID, 0x01]) + (gap - 9).to_bytes(7, "big") + bytes(gap - 9)
    known = _vint(data, size_at, False)[0] != (1 << (7 * length)) - 1
    if known:
        content = len(data) - start
        if content >= (1 << (7 * length)) - 1:
            raise ValueError("the padded WebM Segment's size does not fit its size field")
        data = (data[:size_at] + ((1 << (7 * length)) | content).to_bytes(length, "big")
                + data[start:])
    part = path.with_name(f".{path.name}.pad")
    part.write_bytes(data)
    part.replace(path)
    return len(data)


def _unpadded_size(path: Path) -> int:
    data = path.read_bytes()
    if path.suffix == ".webm":
        last = webm_segment(data)[3]
        return last if last is not None else len(data)
    boxes = mp4_boxes(data)
    kind, offset, _ = boxes[-1]
    return offset if kind == FREE and len(boxes) > 1 else len(data)


def padding_target(current: int, groups: Sequence[Sequence[int]], seed: int, key: Sequence[int]) -> int:
    """The size to pad a catch file of ``current`` bytes to: one of the scored sizes of
    ``groups`` (one group per condition it is shown in), drawn with a generator seeded by ``seed``
    and ``key``, among those within every group's range and at least 8 bytes above ``current``.
    ``current`` when there is none."""
    pooled = sorted(s for group in groups for s in group)
    if not pooled:
        return current
    low = max(min(group) for group in groups if group)
    high = min(max(group) for group in groups if group)
    inside = [s for s in pooled if low <= s <= high] if low <= high else pooled
    eligible = [s for s in inside if s >= current + 8]
    if not eligible:
        return current
    rng = np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(_PAD_DOMAIN, *key)))
    return int(eligible[int(rng.integers(len(eligible)))])


def pad_catch_videos(media: Path, seed: int, stimuli: Iterable[dict]) -> dict[str, int]:
    """Pad every catch question video among the manifest entries ``stimuli`` (``files``, ``role``,
    ``index`` and, in a set with factors, ``condition``; else ``algorithm``) to the sizes of the
    scored question videos of its condition and format; returns file name -> size after."""
    from training.render.stimulus_task import name_key

    entries = list(stimuli)
    done: dict[str, int] = {}
    for fmt, pad in (("mp4", pad_mp4), ("webm", pad_webm)):
        scored: dict[str, list[int]] = {}
        for s in entries:
            name = s.get("files", {}).get("question", {}).get(fmt)
            if s["role"] == "trial" and name:
                scored.setdefault(s.get("condition", s["algorithm"]), []).append(
                    (media / name).stat().st_size)
        for s in entries:
            name = s.get("files", {}).get("question", {}).get(fmt)
            if s["role"] != "catch" or not name:
                continue
            place = s.get("condition")
            groups = [scored.get(place, [])] if place is not None else list(scored.values())
            path = media / name
            target = padding_target(_unpadded_size(path), groups, seed,
                                    (name_key(place or "catch"), int(s["index"]), len(fmt)))
            done[name] = pad(path, target)
    return done
