"""The instructions page's picture: a frame of a practice video in which the robots' numbers can be
read.

A video's first frame (its poster) shows the team packed together at the start, numbers on top of
each other. The picture is instead the frame of the study's first practice video (its question
version: one colour, no goal) where the robots are furthest apart: each frame's robots (every
pixel unlike the arena's background) are grown by a margin, and the frame whose grown shapes cover
the most area is the one with the fewest robots close together. It is worked out once per study,
from the video file alone, and kept in the data folder (``illustrations/``).

A practice video is not scored, and its question version shows nothing of the leader, so one
picture serves every participant of the study.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.storage.models import Condition, Stimulus
from app.study.store import StudyContext

__all__ = ["best_frame", "ensure_illustration", "illustration_file", "illustration_source",
           "make_illustration", "pick_frame_index"]

_LOCK = threading.Lock()
# Frames are compared at this width (pixels): enough to tell the robots apart, quick to compare.
_WORK_SIZE = 160


def illustration_source(session: Session, study: StudyContext) -> tuple[Path, str] | None:
    """(question video file, its token) of the first condition's first practice video; None if the
    study has no practice videos."""
    row = session.execute(
        select(Stimulus.question_token, Stimulus.formats)
        .join(Condition, Stimulus.condition_id == Condition.id)
        .where(Stimulus.study_id == study.id, Stimulus.role == "demo")
        .order_by(Condition.position, Stimulus.index).limit(1)).first()
    if row is None:
        return None
    formats = list(row.formats)
    fmt = "mp4" if "mp4" in formats else formats[0]
    return study.media_dir / f"{row.question_token}.{fmt}", row.question_token


def _frames(video: Path):  # noqa: ANN202 - a generator of (height, width, 3) uint8 frames
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    width, height = meta["size"]
    try:
        for raw in reader:
            yield np.frombuffer(raw, np.uint8).reshape(height, width, 3)
    finally:
        reader.close()


def _background(frame: np.ndarray) -> np.ndarray:
    """The commonest colour of a frame (the arena's floor)."""
    packed = (frame[..., 0].astype(np.int32) << 16) | (frame[..., 1].astype(np.int32) << 8) | frame[..., 2]
    values, counts = np.unique(packed, return_counts=True)
    top = int(values[np.argmax(counts)])
    return np.array([(top >> 16) & 255, (top >> 8) & 255, top & 255], np.int16)


def _spread(small: np.ndarray, background: np.ndarray) -> float:
    """Area covered by the frame's robots grown by a margin (larger: robots further apart)."""
    from scipy.ndimage import binary_dilation

    robots = np.abs(small.astype(np.int16) - background).max(axis=-1) > 48
    margin = max(1, small.shape[1] // 40)
    grown = binary_dilation(robots, structure=np.ones((3, 3), bool), iterations=margin)
    return float(grown.sum())


def pick_frame_index(frames: list[np.ndarray]) -> int:
    """Index of the frame with the robots furthest apart (the earliest of equals)."""
    if not frames:
        raise ValueError("the video has no frames")
    step = max(1, frames[0].shape[1] // _WORK_SIZE)
    small = [f[::step, ::step] for f in frames]
    background = _background(small[0])
    spreads = [_spread(f, background) for f in small]
    return int(np.argmax(spreads))


def best_frame(video: Path) -> np.ndarray:
    """The frame of ``video`` in which the robots are furthest apart."""
    frames = list(_frames(video))
    return frames[pick_frame_index(frames)]


def illustration_file(data_dir: Path, slug: str, token: str) -> Path:
    return Path(data_dir) / "illustrations" / f"{slug}-{token}.png"


def make_illustration(video: Path, out: Path) -> Path | None:
    """Write ``out`` (the picture from ``video``) unless it is there; None if the video is not."""
    if out.is_file():
        return out
    if not video.is_file():
        return None
    with _LOCK:
        if out.is_file():
            return out
        from PIL import Image

        frame = best_frame(video)
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_suffix(f".{os.getpid()}.part")
        Image.fromarray(frame).save(partial, format="PNG")
        os.replace(partial, out)  # atomic: another worker process never reads half a file
    return out


def ensure_illustration(data_dir: Path, session: Session, study: StudyContext) -> Path | None:
    """The study's instructions picture (made now if missing); None if the study has no practice
    video to take it from."""
    found = illustration_source(session, study)
    if found is None:
        return None
    video, token = found
    return make_illustration(video, illustration_file(data_dir, study.slug, token))
