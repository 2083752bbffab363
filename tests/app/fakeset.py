"""A small, real stimulus set for the site's tests and benchmarks (manifest per API.md + tiny videos).

The videos are genuine WebM/MP4 files written with imageio (a few grey dots drifting on black), so
browsers can play and seek them; they carry no information about the leader.
"""

from __future__ import annotations

import json
import secrets
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

__all__ = ["write_fake_stimulus_set"]


def _frames(n_agents: int, size: int, count: int, rng: np.random.Generator, colour_leader: bool,
            leader_slot: int) -> np.ndarray:
    frames = np.zeros((count, size, size, 3), dtype=np.uint8)
    start = rng.uniform(0.2, 0.8, (n_agents, 2))
    drift = rng.uniform(-0.2, 0.2, (n_agents, 2))
    for t in range(count):
        pos = np.clip(start + drift * t / max(count - 1, 1), 0.05, 0.95)
        for slot, (x, y) in enumerate(pos):
            cx, cy = int(x * (size - 1)), int(y * (size - 1))
            colour = (230, 60, 60) if colour_leader and slot == leader_slot else (200, 200, 200)
            frames[t, max(cy - 2, 0):cy + 3, max(cx - 2, 0):cx + 3] = colour
    return frames


def _write_video(path: Path, frames: np.ndarray, fps: int) -> None:
    codec = "libvpx" if path.suffix == ".webm" else "libx264"
    params = ["-b:v", "200k"] if codec == "libvpx" else ["-movflags", "+faststart"]
    writer = imageio.get_writer(path, format="FFMPEG", fps=fps, codec=codec, pixelformat="yuv420p",
                                macro_block_size=16, output_params=params)
    with writer:
        for frame in frames:
            writer.append_data(frame)


def write_fake_stimulus_set(out_dir: Path, algorithms: tuple[str, ...] = ("scripted_pd",), *,
                            demos: int = 1, trials: int = 2, n_agents: int = 6, seconds: float = 2.0,
                            fps: int = 10, size: int = 64, formats: tuple[str, ...] = ("webm", "mp4"),
                            seed: int = 0, share_media: bool = True, catch: int = 0) -> Path:
    """Write ``out_dir/manifest.json`` and ``out_dir/media``; returns the manifest path.

    With ``share_media`` every stimulus reuses one pair of encoded videos (copied under its own
    tokens), which keeps large sets for the benchmark quick to write. ``catch`` adds that many
    attention-check stimuli (role ``catch``, algorithm ``leader_only``, as ``training.render.stimuli``).
    """
    rng = np.random.default_rng(seed)
    media = out_dir / "media"
    media.mkdir(parents=True, exist_ok=True)
    count = max(int(round(seconds * fps)), 2)
    cache: dict[str, bytes] = {}
    stimuli = []
    places = [(a, role) for a in algorithms for role in ("demo", "trial")] + [("leader_only", "catch")]
    for algorithm, role in places:
        how_many = {"demo": demos, "trial": trials, "catch": catch}[role]
        for index in range(how_many):
            labels = list(range(1, n_agents + 1))
            leader_slot = int(rng.integers(n_agents))
            files: dict = {"question": {}, "review": {}}
            qid, rid, pid = (secrets.token_hex(8) for _ in range(3))
            for part, token, colour in (("question", qid, False), ("review", rid, True)):
                frames = None
                for fmt in formats:
                    target = media / f"{token}.{fmt}"
                    key = f"{part}.{fmt}"
                    if share_media and key in cache:
                        target.write_bytes(cache[key])
                    else:
                        if frames is None:
                            frames = _frames(n_agents, size, count, rng, colour, leader_slot)
                        _write_video(target, frames, fps)
                        cache[key] = target.read_bytes()
                    files[part][fmt] = target.name
            poster = media / f"{pid}.png"
            imageio.imwrite(poster, _frames(n_agents, size, 1, rng, False, 0)[0])
            files["poster"] = poster.name
            stimuli.append({
                "id": secrets.token_hex(8), "algorithm": algorithm, "role": role,
                "index": index, "leader_label": labels[leader_slot], "labels": labels,
                "n_agents": n_agents, "seed": seed * 1000 + len(stimuli),
                "goal": [0.0, 0.9], "success": True, "files": files})
    manifest = {
        "format": "leaderid-stimuli", "schema_version": 1, "created_by": "tests/app/fakeset.py",
        "seed": seed, "n_agents": n_agents, "demos": demos, "trials": trials, "catch": catch,
        "algorithms": list(algorithms),
        "video": {"fps": fps, "seconds": seconds, "size": size, "formats": list(formats)},
        "stimuli": stimuli,
    }
    path = out_dir / "manifest.json"
    path.write_text(json.dumps(manifest, indent=1))
    return path

