"""Encoding videos and posters with ffmpeg, and reading back the metadata a file carries.

Videos are rendered straight into yuv420p planes (BT.601, tagged as such), so ffmpeg (from
imageio-ffmpeg) only encodes; one ffmpeg process writes all requested formats from one pass over
the frames. Files carry no metadata beyond what the muxers must write (``-map_metadata -1``,
bitexact: no encoder version, no date, no title), and the same episode always gives
byte-identical files.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path

from sim.episodes import Episodes
from training.render.clip import FORMATS, QUESTION, VideoSpec
from training.render.frames import render_frames, scene_frames

__all__ = ["codec_args", "write_video", "write_poster", "probe_metadata"]

_COLOUR_TAGS = ["-colorspace", "smpte170m", "-color_primaries", "smpte170m", "-color_trc", "smpte170m",
                "-color_range", "tv"]


def _ffmpeg_exe() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def codec_args(fmt: str, spec: VideoSpec) -> list[str]:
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
        codec = codec_args(fmt, spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        cmd += ["-map", "0:v", "-an", "-sn", "-dn", "-map_metadata", "-1", "-map_chapters", "-1",
                "-pix_fmt", "yuv420p", *_COLOUR_TAGS, "-fflags", "+bitexact", "-flags:v", "+bitexact",
                *codec, str(path)]
    frames = scene_frames(episodes, index, version, spec, "yuv")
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
