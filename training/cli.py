"""``leaderid episodes``, ``leaderid evaluate`` and ``leaderid train ...``.

``train`` gathers its sub-commands from the modules in TRAIN_MODULES, each with
``register(train_subparsers)``; a module that does not exist yet is skipped.
"""

from __future__ import annotations

import argparse
import importlib
import json

TRAIN_MODULES = ("training.ppo_cli", "training.zheng_cli", "training.pipeline_cli")


def add_rollout_arguments(p: argparse.ArgumentParser, *, episodes: int = 1000) -> None:
    p.add_argument("--controller", required=True, help="bundled name (random, scripted_pd, naive, zheng, ours, cotrained) or checkpoint path")
    p.add_argument("--episodes", type=int, default=episodes, help=f"number of episodes (default {episodes})")
    p.add_argument("--n-agents", type=int, default=6, help="team size, leader included (default 6)")
    p.add_argument("--goal-at-top", action="store_true", help="test goals: x uniform in [-1, 1], y = 0.9")
    p.add_argument("--seed", type=int, default=0, help="seed of starts, goals, display order and sampling")


def register(sub: argparse._SubParsersAction) -> None:
    ep = sub.add_parser("episodes", help="roll out a controller and write episodes (.npz)")
    add_rollout_arguments(ep)
    ep.add_argument("--out", required=True, help="output file, e.g. episodes.npz")
    ep.set_defaults(func=_episodes)

    ev = sub.add_parser("evaluate", help="team success, return, steps to goal and task reward of a controller")
    add_rollout_arguments(ev)
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.set_defaults(func=_evaluate)

    train = sub.add_parser("train", help="training stages")
    train_sub = train.add_subparsers(dest="train_command", metavar="STAGE")
    train_sub.required = True
    for name in TRAIN_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(train_sub)
    from training.pipeline_cli import register_report

    register_report(sub)


def rollout_from_args(args: argparse.Namespace):
    from sim.rollout import rollout
    from sim.scenario import LeaderFollowerConfig
    from training.controllers import load_controller

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    cfg = LeaderFollowerConfig(n_agents=args.n_agents, goal_at_top=args.goal_at_top)
    controller = load_controller(args.controller)
    return rollout(controller, cfg, args.episodes, args.seed)


def _episodes(args: argparse.Namespace) -> int:
    from sim.episodes import save_episodes
    from sim.rollout import episode_metrics

    ep = rollout_from_args(args)
    path = save_episodes(ep, args.out)
    m = episode_metrics(ep)
    print(f"wrote {ep.n_episodes} episodes of {ep.controller} (n={ep.n_agents}, success {m['success_rate']:.3f}) to {path}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from sim.rollout import episode_metrics

    ep = rollout_from_args(args)
    m = episode_metrics(ep)
    if args.json:
        print(json.dumps({"controller": args.controller, "n_agents": args.n_agents, "goal_at_top": args.goal_at_top,
                          "seed": args.seed, **m}))
    else:
        steps = "n/a" if m["mean_steps_to_goal"] is None else f"{m['mean_steps_to_goal']:.1f}"
        print(f"controller {args.controller}, n={args.n_agents}, {m['episodes']} episodes, seed {args.seed}")
        print(f"  success rate        {m['success_rate']:.3f}  (centroid within 0.15 and every agent within 0.25·√(n/6) at the end)")
        print(f"  strict success      {m['strict_success_rate']:.3f}  (every agent within 0.12: the reference's bonus radius)")
        print(f"  leader at the goal  {m['leader_at_goal_rate']:.3f}")
        print(f"  agents at the goal  {m['agent_at_goal_rate']:.3f}")
        print(f"  final distance      {m['mean_final_distance']:.3f}  (mean over agents)")
        print(f"  task reward         {m['task_reward']:.2f}  (per agent, progress only)")
        print(f"  mean return         {m['mean_return']:.2f}  (per agent, progress + bonus)")
        print(f"  mean steps to goal  {steps}")
    return 0
