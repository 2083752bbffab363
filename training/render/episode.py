"""Every file of one episode under descriptive names, for looking at by hand (``leaderid render``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from sim.episodes import Episodes
from training.render.clip import FORMATS, VERSIONS, VideoSpec, check_index
from training.render.figures import plot_paths, snapshot_strip
from training.render.video import codec_args, write_poster, write_video

__all__ = ["render_episode"]


def render_episode(episodes: Episodes, index: int, out_dir: str | Path, spec: VideoSpec | None = None,
                   formats: Sequence[str] = FORMATS, prefix: str = "episode") -> list[Path]:
    """Both versions in every format, the poster, the path plot and the snapshot strip of one episode.

    Descriptive names (``{prefix}{index}_question.mp4``...) for looking by hand; study sets use
    opaque names instead (``training.render.stimuli``).
    """
    spec = spec or VideoSpec()
    index = check_index(episodes, index)
    for fmt in formats:
        codec_args(fmt, spec)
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
