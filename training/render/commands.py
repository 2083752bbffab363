"""``leaderid stimuli build|check`` (stimulus sets for a study) and ``leaderid render`` (one episode)."""

from __future__ import annotations

import argparse
import time

PAPER_ALGORITHMS = "scripted_pd,zheng,naive,ours"


def register(sub: argparse._SubParsersAction) -> None:
    st = sub.add_parser("stimuli", help="stimulus sets (videos + manifest) for a human study")
    st_sub = st.add_subparsers(dest="stimuli_command", metavar="STIMULI_COMMAND")
    st_sub.required = True

    build = st_sub.add_parser("build", help="roll out each algorithm on test goals, render question and review videos, write DIR/manifest.json")
    build.add_argument("--algorithms", default=PAPER_ALGORITHMS,
                       help=f"comma-separated controller names (default {PAPER_ALGORITHMS})")
    build.add_argument("--demos", type=int, default=3, help="demo stimuli per algorithm (default 3)")
    build.add_argument("--trials", type=int, default=50, help="scored trial stimuli per algorithm (default 50)")
    build.add_argument("--n-agents", type=int, default=6, help="team size, leader included (default 6)")
    build.add_argument("--seed", type=int, default=None,
                       help="seed of episodes, ids and file names (default 0; use a secret random one for a real study)")
    build.add_argument("--out", required=True, help="output folder (resumable: files already there are kept)")
    build.add_argument("--size", type=int, default=480, help="video width and height in pixels (default 480)")
    build.add_argument("--seconds", type=float, default=5.0, help="video length (default 5)")
    build.add_argument("--fps", type=int, default=30, help="frames per second (default 30)")
    build.add_argument("--formats", default="mp4",
                       help="video formats (default mp4, which every current browser plays; webm,mp4 adds VP9)")
    build.add_argument("--catch", type=int, default=0,
                       help="attention-check stimuli (only the leader moves; default 0)")
    build.add_argument("--clutter", default="none",
                       help="distractor shapes in the videos: none (default), medium or high")
    build.add_argument("--workers", type=int, default=2, help="rendering processes (default 2)")
    build.add_argument("--no-progress", action="store_true", help="no progress bar")
    build.set_defaults(func=_build)

    check = st_sub.add_parser("check", help="validate a stimulus set (manifest and media files) and summarise it")
    check.add_argument("dir", help="folder holding manifest.json (or the manifest itself)")
    check.set_defaults(func=_check)

    render = sub.add_parser("render", help="render one episode of an episode file: both videos, poster, path plot, snapshot strip")
    render.add_argument("episodes", help="episode file (.npz) from `leaderid episodes`")
    render.add_argument("--index", type=int, default=0, help="episode to render (default 0)")
    render.add_argument("--out", required=True, help="output folder")
    render.add_argument("--size", type=int, default=480, help="video width and height in pixels (default 480)")
    render.add_argument("--seconds", type=float, default=5.0, help="video length (default 5)")
    render.add_argument("--fps", type=int, default=30, help="frames per second (default 30)")
    render.add_argument("--formats", default="webm,mp4", help="video formats (default webm,mp4)")
    render.set_defaults(func=_render)


def _build(args: argparse.Namespace) -> int:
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


def _check(args: argparse.Namespace) -> int:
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


def _render(args: argparse.Namespace) -> int:
    from sim.episodes import load_episodes
    from training.render.clip import VideoSpec
    from training.render.episode import render_episode

    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    episodes = load_episodes(args.episodes)
    paths = render_episode(episodes, args.index, args.out, VideoSpec(args.size, args.fps, args.seconds), formats)
    for path in paths:
        print(path)
    return 0
