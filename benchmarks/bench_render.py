"""Render benchmark: the default study's stimulus set, 4 algorithms × 53 episodes × 2 versions in
the default study's formats (MP4 only: 424 videos + 212 posters; ``--formats webm,mp4`` adds VP9).

``python benchmarks/bench_render.py [--workers 2] [--size 480] [--formats mp4] [--match-count]
[--keep DIR] [--json]``

Builds the set from scratch in a temporary folder (nothing resumed) and prints what was rendered,
the total time, videos per second and CPU seconds (this process and its children: workers and
ffmpeg). This is the work the first ``leaderid serve`` on a fresh clone does before it serves; the
goal is that start within 90 s on a quiet 2-core machine, so the set in well under that.

Algorithms whose bundled artifacts are not there yet are left out and the output says so: then
the set rendered is smaller than the default one. ``--match-count`` renders the available
algorithms with more trials, so that the number of videos equals the default set's; that is a
stand-in for the same amount of work, printed as such, not the default set itself.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.cpu_time import cpu_seconds  # noqa: E402

PAPER = ["scripted_pd", "zheng", "naive", "ours"]
DEMOS, TRIALS = 3, 50
GOAL_SECONDS = 90.0  # the first `leaderid serve` (this build and the rest of the start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="rendering processes (default 2)")
    from app.paths import DEFAULT_STUDY_FILE
    from app.study.definition import load_study_definition

    video = load_study_definition(DEFAULT_STUDY_FILE).video
    parser.add_argument("--size", type=int, default=video.size,
                        help=f"video size (default {video.size}, the default study's)")
    parser.add_argument("--formats", default=",".join(video.formats),
                        help=f"video formats (default {','.join(video.formats)}, the default study's)")
    parser.add_argument("--match-count", action="store_true",
                        help="if algorithms are missing, render the available ones with more trials so the video count matches the default set (a stand-in)")
    parser.add_argument("--keep", help="build here and keep the files (default: a temporary folder, removed)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    args = parser.parse_args(argv)

    from training.controllers import available_controllers
    from training.render.manifest import load_manifest
    from training.render.stimuli import build_stimulus_set

    available = [a for a in PAPER if a in available_controllers()]
    missing = [a for a in PAPER if a not in available]
    if not available:
        print(f"none of {', '.join(PAPER)} is available; nothing to benchmark", file=sys.stderr)
        return 2
    full = not missing
    trials = TRIALS
    if missing and args.match_count:
        trials = math.ceil(len(PAPER) * (DEMOS + TRIALS) / len(available)) - DEMOS
    formats = tuple(f.strip() for f in args.formats.split(",") if f.strip())
    default_videos = len(PAPER) * (DEMOS + TRIALS) * 2 * len(formats)

    out = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_render_"))
    if args.keep and (out / "manifest.json").exists():
        print(f"{out} already holds a set; a benchmark needs an empty folder", file=sys.stderr)
        return 2
    load_before = os.getloadavg()
    cpu0, t0 = cpu_seconds(), time.perf_counter()
    try:
        path = build_stimulus_set(out, available, demos=DEMOS, trials=trials, size=args.size, seed=12345,
                                  seconds=video.seconds, fps=video.fps, formats=formats,
                                  workers=args.workers, progress=not args.json)
        wall = time.perf_counter() - t0
        cpu = cpu_seconds() - cpu0
        manifest = load_manifest(path, check_files=True)
        media = out / "media"
        sizes: dict[str, list[int]] = {}
        for p in media.iterdir():
            sizes.setdefault(p.suffix.lstrip("."), []).append(p.stat().st_size)
    finally:
        if not args.keep:
            shutil.rmtree(out, ignore_errors=True)
    episodes = len(manifest["stimuli"])
    videos = episodes * 2 * len(manifest["video"]["formats"])
    if full:
        what = (f"the default set: {len(PAPER)} algorithms × {DEMOS + TRIALS} episodes × 2 versions × "
                f"{len(formats)} format{'s' if len(formats) > 1 else ''} ({', '.join(formats)})")
    elif trials != TRIALS:
        what = (f"STAND-IN, not the default set: {', '.join(available)} only ({', '.join(missing)} not available yet), "
                f"{DEMOS + trials} episodes each so that the video count matches the default set's {default_videos}")
    else:
        what = (f"PART of the default set: {', '.join(available)} only ({', '.join(missing)} not available yet), "
                f"{DEMOS + TRIALS} episodes each; the default set is {default_videos} videos")
    result = {
        "rendered": what, "algorithms": available, "missing": missing, "episodes": episodes, "videos": videos,
        "posters": episodes, "size": args.size, "formats": list(formats), "workers": args.workers,
        "wall_s": round(wall, 2),
        "videos_per_s": round(videos / wall, 2), "cpu_s": round(cpu, 1), "cpu_s_per_video": round(cpu / videos, 3),
        "mean_kB": {k: round(sum(v) / len(v) / 1000, 1) for k, v in sorted(sizes.items())},
        "cores": os.cpu_count(), "load_avg_before": [round(x, 2) for x in load_before],
        "load_avg_after": [round(x, 2) for x in os.getloadavg()],
        "goal": f"default set ({default_videos} videos) in <= {GOAL_SECONDS:.0f} s",
        "goal_met": (wall <= GOAL_SECONDS) if full else None,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"rendered: {what}")
    print(f"  {episodes} episodes -> {videos} videos + {episodes} posters at {args.size} px, {args.workers} workers")
    print(f"  total time      {wall:.1f} s")
    print(f"  videos/s        {videos / wall:.2f}")
    print(f"  CPU time        {cpu:.1f} s ({cpu / videos:.3f} s per video; {os.cpu_count()} cores)")
    print(f"  mean file size  {', '.join(f'{k} {v} kB' for k, v in result['mean_kB'].items())}")
    print(f"  load average    {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after (other work on the machine slows this run)")
    if full:
        print(f"  goal ({result['goal']}): {'met' if wall <= GOAL_SECONDS else 'NOT met'}")
    else:
        print(f"  goal ({result['goal']}): not measured, the default set could not be rendered")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
