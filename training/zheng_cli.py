"""``leaderid train zheng``: the Zheng et al. baseline, a GA co-optimised against a CNN observer."""

from __future__ import annotations

import argparse

from training.zheng_ga import GAConfig

_D = GAConfig()


def register(train_sub: argparse._SubParsersAction) -> None:
    p = train_sub.add_parser("zheng", help="Zheng et al.: GA-tuned private flocking co-optimised against a CNN observer")
    p.add_argument("--generations", type=int, default=_D.generations, help=f"GA generations (default {_D.generations})")
    p.add_argument("--seed", type=int, default=0, help="seed of the GA, the CNN and the episodes (default 0)")
    p.add_argument("--out", default=None, help="run folder (default runs/leader_follower__zheng__SEED__TIME)")
    p.add_argument("--population", type=int, default=_D.population, help=f"genomes per generation (default {_D.population})")
    p.add_argument("--episodes", type=int, default=_D.episodes,
                   help=f"episodes per genome and generation (default {_D.episodes}); the population runs as one batch")
    p.add_argument("--crossover", type=float, default=_D.crossover, help=f"crossover probability (default {_D.crossover})")
    p.add_argument("--mutation", type=float, default=_D.mutation, help=f"per-gene mutation probability (default {_D.mutation})")
    p.add_argument("--beta", type=float, default=_D.beta, help=f"task weight once the task is good (default {_D.beta})")
    p.add_argument("--task-poor", type=float, default=_D.task_poor,
                   help=f"the task objective above which only the task counts (default {_D.task_poor})")
    p.add_argument("--initial", default=None, help="genome JSON to seed the first population with (e.g. training/bundled/zheng.json)")
    p.add_argument("--top-goal-share", type=float, default=_D.top_goal_share,
                   help=f"share of episodes with the goal at the top, the rest in the paper's region (default "
                        f"{_D.top_goal_share}: every method's training distribution, training/goals.py)")
    p.add_argument("--training-goals", action="store_true", help="the paper's region only (same as --top-goal-share 0)")
    p.add_argument("--eval-episodes", type=int, default=_D.eval_episodes, help=f"test episodes of the best genome (default {_D.eval_episodes})")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's choice; 1 when sharing the CPU)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_train_zheng)


def _train_zheng(args: argparse.Namespace) -> int:
    from pathlib import Path

    from training.runs import make_run_dir
    from training.zheng import genes_to_dict, load_genome_controller
    from training.zheng_stage import train_zheng

    initial = None
    if args.initial is not None:
        initial = genes_to_dict(load_genome_controller(Path(args.initial)).genes[0])
    cfg = GAConfig(generations=args.generations, seed=args.seed, population=args.population, episodes=args.episodes,
                   crossover=args.crossover, mutation=args.mutation, beta=args.beta, task_poor=args.task_poor,
                   top_goal_share=0.0 if args.training_goals else args.top_goal_share, eval_episodes=args.eval_episodes, threads=args.threads,
                   initial=initial)
    cfg.validate()
    run_dir = make_run_dir("leader_follower", "zheng", args.seed, args.out)
    result = train_zheng(cfg, run_dir, progress=not args.no_progress)
    m = result.metrics
    print(f"wrote {run_dir}/genome.json (use it as --controller {run_dir}/genome.json) and {run_dir}/cnn.pt")
    for goal_set in ("region", "top"):
        r = m[goal_set]
        print(f"  {goal_set}: success {r['success_rate']:.3f} on {m['eval_episodes']} test episodes (n={m['n_agents']}); "
              f"co-trained CNN accuracy {r.get('cnn_accuracy', float('nan')):.3f}")
    print(f"  trained in {m.get('train_seconds', float('nan'))} s")
    return 0
