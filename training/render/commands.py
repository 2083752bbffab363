"""``leaderid stimuli build|check`` (stimulus sets for a study) and ``leaderid render`` (one episode)."""

from __future__ import annotations

import argparse
import time

PAPER_ALGORITHMS = "scripted_pd,zheng,naive,ours"


def _video_arguments(p: argparse.ArgumentParser, formats: str, formats_help: str) -> None:
    p.add_argument("--size", type=int, default=480, help="video width and height in pixels (default 480)")
    p.add_argument("--seconds", type=float, default=5.0, help="video length (default 5)")
    p.add_argument("--fps", type=int, default=30, help="frames per second (default 30)")
    p.add_argument("--formats", default=formats, help=formats_help)


def build_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algorithms", default=PAPER_ALGORITHMS,
                   help=f"comma-separated controller names (default {PAPER_ALGORITHMS})")
    p.add_argument("--demos", type=int, default=3, help="demo stimuli per algorithm (default 3)")
    p.add_argument("--trials", type=int, default=50, help="scored trial stimuli per algorithm (default 50)")
    p.add_argument("--n-agents", type=int, default=6, help="team size, leader included (default 6)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of episodes, ids and file names (default 0; use a secret random one for a real study)")
    p.add_argument("--out", required=True, help="output folder (resumable: files already there are kept)")
    _video_arguments(p, "mp4", "video formats (default mp4, which every current browser plays; webm,mp4 adds VP9)")
    p.add_argument("--catch", type=int, default=0,
                   help="attention-check stimuli (only the leader moves; default 0)")
    p.add_argument("--clutter", default="none",
                   help="distractor shapes in the videos: none (default), medium or high")
    p.add_argument("--workers", type=int, default=2, help="rendering processes (default 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def check_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="folder holding manifest.json (or the manifest itself)")


def render_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("episodes", help="episode file (.npz) from `leaderid episodes`")
    p.add_argument("--index", type=int, default=0, help="episode to render (default 0)")
    p.add_argument("--out", required=True, help="output folder")
    _video_arguments(p, "webm,mp4", "video formats (default webm,mp4)")


def build(args: argparse.Namespace) -> int:
    from training.render.manifest import load_manifest
    from training.render.stimuli import build_stimulus_set

    if args.seed is None:
        args.seed = 0
        print("note: seed 0 (the default) is for trying things out; a deployed study needs a secret random "
              "seed, since ids, file names and leaders all follow from it")
    start = time.perf_counter()
    path = build_stimulus_set(args.out, args.algorithms, demos=args.demos, trials=args.trials,
                              n_agents=args.n_agents, seed=args.seed, size=args.size, seconds=args.seconds,
                              fps=args.fps, formats=args.formats, workers=args.workers,
                              progress=not args.no_progress, clutter=args.clutter,
                              catch=args.catch)
    manifest = load_manifest(path, check_files=True)
    n = len(manifest["stimuli"])
    videos = n * 2 * len(manifest["video"]["formats"])
    print(f"{n} stimuli ({len(manifest['algorithms'])} algorithms × ({manifest['demos']} demos + "
          f"{manifest['trials']} trials)), {videos} videos and {n} posters in {time.perf_counter() - start:.1f} s; "
          f"manifest {path}")
    return 0


def check(args: argparse.Namespace) -> int:
    from training.render.manifest import load_manifest

    manifest = load_manifest(args.dir, check_files=True)
    video = manifest["video"]
    print(f"stimulus set OK: seed {manifest['seed']}, n = {manifest['n_agents']}, {video['size']} px, "
          f"{video['seconds']:g} s at {video['fps']} fps, formats {', '.join(video['formats'])}")
    for algorithm in manifest["algorithms"]:
        trials = [s for s in manifest["stimuli"] if s["algorithm"] == algorithm and s["role"] == "trial"]
        demos = sum(1 for s in manifest["stimuli"] if s["algorithm"] == algorithm and s["role"] == "demo")
        rate = sum(s["success"] for s in trials) / len(trials) if trials else float("nan")
        print(f"  {algorithm:14s} {demos} demos, {len(trials)} trials, team success on trials {rate:.2f}")
    return 0


def render(args: argparse.Namespace) -> int:
    from sim.episodes import load_episodes
    from training.render.clip import VideoSpec
    from training.render.episode import render_episode

    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    episodes = load_episodes(args.episodes)
    paths = render_episode(episodes, args.index, args.out, VideoSpec(args.size, args.fps, args.seconds), formats)
    for path in paths:
        print(path)
    return 0
