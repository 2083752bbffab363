"""Clutter benchmark: CPU time per video with ``clutter = "high"`` against ``"none"``, in one run.

``python benchmarks/bench_clutter.py [--episodes 6] [--repeats 3] [--size 480] [--seconds 5]
[--fps 30] [--formats mp4] [--json]``

Rolls out ``--episodes`` scripted-PD episodes (goal at the top, 6 agents, as in a study), then
writes the question and the review video of each, in the default study's format, once per clutter
level, the levels interleaved episode by episode and the whole repeated ``--repeats`` times so
that other load on the machine falls on both alike. CPU time is this process's and its children's
(ffmpeg): the rasterising and the encoding, which is what a stimulus build spends per video. The
target is high <= 1.2 x none. Timings only; the tests never assert a time.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.cpu_time import cpu_seconds  # noqa: E402

LEVELS = ("none", "high")
TARGET = 1.2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6, help="episodes per level and repeat (default 6)")
    parser.add_argument("--repeats", type=int, default=3, help="passes over the episodes (default 3)")
    parser.add_argument("--size", type=int, default=480, help="video size (default 480)")
    parser.add_argument("--seconds", type=float, default=5.0, help="video length (default 5)")
    parser.add_argument("--fps", type=int, default=30, help="frames per second (default 30)")
    parser.add_argument("--formats", default="mp4", help="video formats (default mp4, the default study's)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    args = parser.parse_args(argv)

    import torch

    from sim.rollout import rollout
    from sim.scenario import LeaderFollowerConfig
    from training.controllers import load_controller
    from training.render.clip import QUESTION, REVIEW, VideoSpec
    from training.render.video import write_video

    torch.set_num_threads(1)
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    episodes = rollout(load_controller("scripted_pd"), LeaderFollowerConfig(n_agents=6, goal_at_top=True),
                       args.episodes, 2026)
    specs = {level: [VideoSpec(args.size, args.fps, args.seconds, clutter=level, clutter_seed=1000 + i)
                     for i in range(args.episodes)] for level in LEVELS}
    out = Path(tempfile.mkdtemp(prefix="bench_clutter_"))
    cpu = dict.fromkeys(LEVELS, 0.0)
    videos = dict.fromkeys(LEVELS, 0)
    try:
        for level in LEVELS:  # warm the caches (fonts, sprites, arena) outside the timing
            write_video(episodes, 0, QUESTION, {f: out / f"warm.{f}" for f in formats}, specs[level][0])
        for _ in range(args.repeats):
            for i in range(args.episodes):
                for level in LEVELS:
                    for version in (QUESTION, REVIEW):
                        c0 = cpu_seconds()
                        write_video(episodes, i, version, {f: out / f"{level}{i}{version}.{f}" for f in formats},
                                    specs[level][i])
                        cpu[level] += cpu_seconds() - c0
                        videos[level] += 1
    finally:
        shutil.rmtree(out, ignore_errors=True)
    per_video = {level: cpu[level] / videos[level] for level in LEVELS}
    ratio = per_video["high"] / per_video["none"]
    result = {"cpu_s_per_video": {k: round(v, 4) for k, v in per_video.items()}, "ratio_high_to_none": round(ratio, 3),
              "target": TARGET, "target_met": ratio <= TARGET, "videos_per_level": videos["none"],
              "size": args.size, "seconds": args.seconds, "fps": args.fps, "formats": formats,
              "load_avg": [round(x, 2) for x in os.getloadavg()]}
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{videos['none']} videos per level ({args.episodes} episodes x 2 versions x {args.repeats} repeats), "
          f"{args.size} px, {args.seconds:g} s at {args.fps} fps, {', '.join(formats)}")
    for level in LEVELS:
        print(f"  clutter = {level!r:8} {per_video[level]:.4f} CPU s per video")
    print(f"  ratio high / none  {ratio:.3f} (target <= {TARGET}: {'met' if ratio <= TARGET else 'NOT met'})")
    print(f"  load average       {os.getloadavg()[0]:.2f} (other work on the machine adds noise to both)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
