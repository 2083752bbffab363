"""``leaderid train naive``: stage 1, Naive MARL (PPO on the task reward alone)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from training.ppo import PPOConfig

DEFAULT_FRAMES = PPOConfig().frames


def register(train_sub: argparse._SubParsersAction) -> None:
    p = train_sub.add_parser("naive", help="stage 1: Naive MARL, PPO on the task reward")
    add_ppo_arguments(p)
    p.set_defaults(func=_train_naive)
    for algo, text in (("ours", "stage 3: PPO on task reward + identity-hiding reward from a frozen adversary"),
                       ("cotrained", "stage 4: like stage 3 while the adversary keeps learning (co-training)")):
        q = train_sub.add_parser(algo, help=text)
        add_ppo_arguments(q)
        q.add_argument("--adversary", default="scalable_lstm",
                       help="adversary name or checkpoint (default: the bundled Scalable-LSTM trained on Naive MARL)")
        q.add_argument("--lambda-mu", type=float, default=1.0, help="weight λ_μ of the identity-hiding reward")
        q.set_defaults(func=_train_identity, algo=algo)
    from training.robust import AGGREGATES, REWARDS, RobustConfig

    d = RobustConfig()
    r = train_sub.add_parser("robust", help="robust hiding: PPO against a population of observers that keep learning")
    add_ppo_arguments(r)
    r.add_argument("--hiding-weight", type=float, default=d.hiding_weight, help=f"λ, the most a step can cost (default {d.hiding_weight})")
    r.add_argument("--hiding-reward", choices=REWARDS, default=d.reward, help=f"per-step penalty (default {d.reward})")
    r.add_argument("--aggregate", choices=AGGREGATES, default=d.aggregate, help=f"over the population (default {d.aggregate})")
    r.add_argument("--observers", default=",".join(d.observers), help=f"architectures of the population (default {','.join(d.observers)})")
    r.add_argument("--observer-steps", type=int, default=d.observer_steps, help=f"observer steps per team update (default {d.observer_steps})")
    r.add_argument("--replay", type=int, default=d.replay, help=f"rollouts kept for the observers (default {d.replay})")
    r.add_argument("--reset-every", type=int, default=d.reset_every, help=f"updates between re-initialisations (default {d.reset_every}; 0: never)")
    r.set_defaults(func=_train_robust)


def add_ppo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help=f"environment frames (default {DEFAULT_FRAMES:,}; the paper used 1e6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder (default runs/{task}__{algo}__{seed}__{time})")
    p.add_argument("--n-envs", type=int, default=PPOConfig().n_envs, help="parallel environments")
    p.add_argument("--init", default=None, help="start from the weights of this policy checkpoint (fine-tuning)")
    p.add_argument("--lr", type=float, default=PPOConfig().lr, help="Adam learning rate")
    p.add_argument("--ent-coef", type=float, default=PPOConfig().ent_coef, help="entropy bonus weight")
    p.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=False,
                   help="bfloat16 autocast for the network (default off: fp32 results do not depend on the CPU)")
    p.add_argument("--top-goal-share", type=float, default=PPOConfig().top_goal_share,
                   help="share of training episodes with the goal at the top, the rest in the paper's region "
                        f"(default {PPOConfig().top_goal_share}: every method's training distribution, training/goals.py)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's choice; 1 when sharing the CPU)")
    p.add_argument("--eval-episodes", type=int, default=1000,
                   help="test episodes at the end (n = 6 and 12, both goal sets)")


def evaluate_policy(controller, episodes: int, seed: int = 0) -> dict:
    """Task metrics at n = 6 and zero-shot n = 12 on both goal sets: keys ``n6_region``, ``n6_top``, ..."""
    from sim.rollout import episode_metrics, rollout
    from training.goals import EVAL_GOAL_SETS, eval_scenario

    return {f"n{n}_{gs}": episode_metrics(rollout(controller, eval_scenario(n, gs), episodes, seed))
            for n in (6, 12) for gs in EVAL_GOAL_SETS}


def plot_learning_curve(history: list[dict], path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = [h["frames"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(frames, [h["charts/task_return"] for h in history], label="task return")
    if any(h.get("charts/extra_return") for h in history):
        ax[0].plot(frames, [h["charts/extra_return"] for h in history], label="identity-hiding return")
    ax[0].set_xlabel("environment frames")
    ax[0].set_ylabel("per-agent return (training rollouts)")
    ax[0].legend()
    ax[1].plot(frames, [h["charts/success_rate"] for h in history], label="team success (stochastic policy)")
    # The robust stage logs each observer's accuracy on every rollout before it trains on it.
    for key in sorted({k for h in history for k in h if k.endswith("/final_accuracy")}):
        ax[1].plot(frames, [h.get(key, float("nan")) for h in history], lw=1,
                   label=key.split("/")[0].split("_", 1)[1] + " accuracy (before training on the rollout)")
    ax[1].set_ylim(-0.02, 1.02)
    ax[1].set_xlabel("environment frames")
    ax[1].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_ppo_stage(algo: str, cfg: PPOConfig, out: str | None, eval_episodes: int, extra_reward=None,
                  on_update=None, policy=None) -> tuple[Path, dict]:
    """Train, save the checkpoint, curve and metrics into the run folder; return (folder, metrics)."""
    from training.policy import PolicyController
    from training.ppo import save_policy, train_ppo
    from training.runs import ScalarLogger, make_run_dir, run_logger, write_config

    run_dir = make_run_dir("goal", algo, cfg.seed, out)
    write_config(run_dir, cfg)
    log = run_logger(run_dir)
    log.info("training %s: %s", algo, cfg)
    scalars = ScalarLogger(run_dir)
    result = train_ppo(cfg, extra_reward=extra_reward, logger=scalars, desc=f"train {algo}", on_update=on_update,
                       policy=policy)
    scalars.close()
    metrics = {"train_seconds": round(result.seconds, 1), "frames": cfg.updates * cfg.frames_per_update,
               "rollout_frames_per_s": round(result.rollout_frames_per_s), "update_frames_per_s": round(result.update_frames_per_s),
               "params": result.policy.num_params()}
    metrics["eval"] = evaluate_policy(PolicyController(result.policy, name=algo), eval_episodes)
    save_policy(run_dir / "checkpoint.pt", result.policy, cfg, algo, metrics)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    plot_learning_curve(result.history, run_dir / "learning_curve.png", f"{algo}: PPO, {metrics['frames']:,} frames")
    log.info("done: %s", json.dumps(metrics))
    return run_dir, metrics


def ppo_config_from_args(args: argparse.Namespace) -> PPOConfig:
    return PPOConfig(frames=args.frames, seed=args.seed, n_envs=args.n_envs, threads=args.threads, lr=args.lr,
                     ent_coef=args.ent_coef, bf16=args.bf16, top_goal_share=args.top_goal_share)


def initial_policy(path: str | None):
    if path is None:
        return None
    from training.policy import PolicyController

    return PolicyController.from_checkpoint(path).policy.train()


def _train_naive(args: argparse.Namespace) -> int:
    if args.frames < 1:
        raise ValueError(f"--frames must be positive, got {args.frames}")
    cfg = ppo_config_from_args(args)
    run_dir, m = run_ppo_stage("naive", cfg, args.out, args.eval_episodes, policy=initial_policy(args.init))
    print(f"run folder: {run_dir}")
    print(f"trained {m['frames']:,} frames in {m['train_seconds']:.0f} s "
          f"(rollout {m['rollout_frames_per_s']:,} frames/s, update {m['update_frames_per_s']:,} frames/s)")
    for key, e in m["eval"].items():
        print(f"  {key}: success {e['success_rate']:.3f}, task reward {e['task_reward']:.1f}")
    return 0


def _train_robust(args: argparse.Namespace) -> int:
    from training.robust import ObserverPopulation, RobustConfig

    rc = RobustConfig(hiding_weight=args.hiding_weight, reward=args.hiding_reward, aggregate=args.aggregate,
                      observers=tuple(o.strip() for o in args.observers.split(",") if o.strip()),
                      observer_steps=args.observer_steps, replay=args.replay, reset_every=args.reset_every,
                      seed=args.seed)
    population = ObserverPopulation(rc)
    cfg = ppo_config_from_args(args)
    run_dir, m = run_ppo_stage("robust", cfg, args.out, args.eval_episodes, policy=initial_policy(args.init),
                               extra_reward=population, on_update=population.on_update)
    population.save(run_dir / "observers")
    print(f"run folder: {run_dir}")
    print(f"trained {m['frames']:,} frames in {m['train_seconds']:.0f} s; observers on the last rollouts: "
          + ", ".join(f"{k} {v:.3f}" for k, v in population.summary()["last10"].items() if k.endswith("final_accuracy")))
    for key, e in m["eval"].items():
        print(f"  {key}: success {e['success_rate']:.3f}, task reward {e['task_reward']:.1f}")
    print(f"next: leaderid observe --controller {run_dir / 'checkpoint.pt'} --goal-at-top")
    return 0


def _train_identity(args: argparse.Namespace) -> int:
    import copy

    from training.adversaries import load_adversary, save_adversary
    from training.identity import AdversaryCoTrainer, IdentityHidingReward

    adversary = copy.deepcopy(load_adversary(args.adversary))
    cotrainer = AdversaryCoTrainer(adversary, seed=args.seed) if args.algo == "cotrained" else None
    cfg = ppo_config_from_args(args)
    run_dir, m = run_ppo_stage(args.algo, cfg, args.out, args.eval_episodes, policy=initial_policy(args.init),
                               extra_reward=IdentityHidingReward(adversary, lam=args.lambda_mu), on_update=cotrainer)
    if cotrainer is not None:
        save_adversary(run_dir / "adversary.pt", adversary, metrics={"history": cotrainer.history[-5:]})
    print(f"run folder: {run_dir}")
    print(f"trained {m['frames']:,} frames in {m['train_seconds']:.0f} s")
    for key, e in m["eval"].items():
        print(f"  {key}: success {e['success_rate']:.3f}, task reward {e['task_reward']:.1f}")
    return 0
