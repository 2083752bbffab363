"""``leaderid episodes`` and ``leaderid evaluate``: roll out a controller, save or score its episodes."""

from __future__ import annotations

import argparse
import json


def _rollout_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", required=True, help="bundled name (random, scripted_pd, naive, zheng, ours, cotrained) or checkpoint path")
    p.add_argument("--episodes", type=int, default=1000, help="number of episodes (default 1000)")
    p.add_argument("--n-agents", type=int, default=6, help="team size, leader included (default 6)")
    p.add_argument("--goal-at-top", action="store_true", help="test goals: x uniform in [-1, 1], y = 0.9")
    p.add_argument("--seed", type=int, default=0, help="seed of starts, goals, display order and sampling")


def episodes_arguments(p: argparse.ArgumentParser) -> None:
    _rollout_arguments(p)
    p.add_argument("--out", required=True, help="output file, e.g. episodes.npz")


def evaluate_arguments(p: argparse.ArgumentParser) -> None:
    _rollout_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _rollout(args: argparse.Namespace):
    from sim.rollout import rollout
    from sim.scenario import LeaderFollowerConfig
    from training.controllers import load_controller

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    cfg = LeaderFollowerConfig(n_agents=args.n_agents, goal_at_top=args.goal_at_top)
    controller = load_controller(args.controller)
    return rollout(controller, cfg, args.episodes, args.seed)


def episodes(args: argparse.Namespace) -> int:
    from sim.episodes import save_episodes
    from sim.rollout import episode_metrics

    ep = _rollout(args)
    path = save_episodes(ep, args.out)
    m = episode_metrics(ep)
    print(f"wrote {ep.n_episodes} episodes of {ep.controller} (n={ep.n_agents}, success {m['success_rate']:.3f}) to {path}")
    return 0


def evaluate(args: argparse.Namespace) -> int:
    from sim.rollout import episode_metrics

    ep = _rollout(args)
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
